"""Score checkpoints under physics profiles that differ in one setting at a time.

A policy trained under ``fast`` physics (Euler, 4 / 8 solver iterations) is scored under
``faithful`` (the MJCF's RK4, MuJoCo's 100 / 50 iterations). This separates the two changes:
each seed folder of RUN is evaluated on C MuJoCo under Euler 4/8 (= ``fast``), RK4 4/8 and
``faithful``, with the same episodes and evaluation seed, and the scores go to a JSON record.

    python experiments/integrator_gap.py RUN [--episodes 20] [--seed 0] --out record.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from nervenet_jax import checkpoint, evaluate
from nervenet_jax.envs.base import PROFILES, PhysicsProfile

VARIANTS: dict[str, PhysicsProfile] = {
    "euler-4/8 (fast)": PROFILES["fast"],
    "rk4-4/8": PROFILES["fast"]._replace(integrator="rk4"),
    "faithful (rk4, MJCF solver)": PROFILES["faithful"],
}


def score(ckpt_path: Path, episodes: int, seed: int) -> dict[str, dict[str, float]]:
    """Per variant, ``evaluate``'s summary of ``ckpt_path`` on its own body (C MuJoCo)."""
    ckpt = checkpoint.load(ckpt_path)
    out = {}
    for name, profile in VARIANTS.items():
        policy = evaluate.policy_for(ckpt, profile=profile)
        res = evaluate.evaluate(policy, episodes=episodes, seed=seed, backend="mujoco")
        out[name] = {k: float(res[k]) for k in ("reward_mean", "reward_std", "length_mean")}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a run folder with seed* checkpoints, or one of them")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    found = checkpoint.seed_files(args.run)
    seeds = {f"seed{k}": found[k] for k in sorted(found)} or {args.run.name: args.run}
    t0 = time.perf_counter()
    record = {"run": str(args.run), "episodes": args.episodes, "eval_seed": args.seed,
              "backend": "mujoco", "scores": {}}
    for name, path in seeds.items():
        record["scores"][name] = score(path, args.episodes, args.seed)
        print(name, {k: round(v["reward_mean"], 1) for k, v in record["scores"][name].items()},
              flush=True)
    record["mean"] = {name: sum(s[name]["reward_mean"] for s in record["scores"].values())
                      / len(seeds) for name in VARIANTS}
    record["wall_s"] = time.perf_counter() - t0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    print("mean", {k: round(v, 1) for k, v in record["mean"].items()})


if __name__ == "__main__":
    main()
