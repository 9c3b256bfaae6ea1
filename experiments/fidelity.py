"""What the ``fast`` physics profile costs in fidelity: each policy on its own body, both profiles.

    python experiments/fidelity.py --models nervenet,mlp,treenet --envs SnakeThree,SnakeFour

Every seed in ``checkpoints/<model>/<Env>/seed*/`` is evaluated over ``--episodes`` episodes
under the profile it was trained with and under the other one (same start states: same
evaluation seed). One record per checkpoint, with the reward ratio ``other / trained``, goes to
``benchmarks/results/fidelity/<model>_<Env>.json``; ``--table`` prints the Markdown summary
(mean over seeds) that ``docs/benchmarks.md`` quotes.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from nervenet_jax import checkpoint, evaluate

OTHER = {"fast": "faithful", "faithful": "fast"}


def measure(path: Path, episodes: int, threads: int | None) -> dict:
    """One checkpoint on its own env under its training profile and the other profile."""
    ck = checkpoint.load(path)
    trained = ck.config.env.profile
    rec = {"checkpoint": str(path), "model": ck.config.network.model, "env": ck.config.env.name,
           "trained_profile": trained, "seed": ck.meta.get("seed"), "episodes": episodes,
           "host": platform.processor() or platform.machine()}
    for profile in (trained, OTHER[trained]):
        policy = evaluate.policy_for(ck, ck.config.env.name, None, profile, 1000)
        t0 = time.perf_counter()
        res = evaluate.evaluate(policy, episodes, backend="mujoco", threads=threads)
        rec[profile] = {k: res[k] for k in ("reward_mean", "reward_std", "length_mean")}
        rec[profile]["eval_s"] = time.perf_counter() - t0
    rec["reward_ratio_other_over_trained"] = (rec[OTHER[trained]]["reward_mean"]
                                             / rec[trained]["reward_mean"])
    return rec


def table(folder: Path) -> str:
    """Markdown: mean over seeds of each (model, env) record file."""
    lines = ["| model | env | trained under | seeds | reward, trained profile | reward, other "
             "profile | ratio other / trained |", "|---|---|---|---|---|---|---|"]
    for file in sorted(folder.glob("*.json")):
        recs = json.loads(file.read_text())
        t = recs[0]["trained_profile"]
        own = np.mean([r[t]["reward_mean"] for r in recs])
        other = np.mean([r[OTHER[t]]["reward_mean"] for r in recs])
        lines.append(f"| {recs[0]['model']} | {recs[0]['env']} | {t} | {len(recs)} | "
                     f"{own:.1f} | {other:.1f} ({OTHER[t]}) | {other / own:.3f} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--models", default="nervenet,mlp,treenet")
    p.add_argument("--envs", default="SnakeThree,SnakeFour")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--threads", type=int)
    p.add_argument("--checkpoints", default="checkpoints")
    p.add_argument("--out", default="benchmarks/results/fidelity")
    p.add_argument("--table", action="store_true", help="only print the summary of the records")
    args = p.parse_args()
    out = Path(args.out)
    if not args.table:
        out.mkdir(parents=True, exist_ok=True)
        for model in args.models.split(","):
            for env in args.envs.split(","):
                seeds = sorted(Path(args.checkpoints, model, env).glob("seed*/checkpoint.npz"))
                if not seeds:
                    print(f"{model}/{env}: no seed checkpoints, skipped", flush=True)
                    continue
                recs = [measure(s, args.episodes, args.threads) for s in seeds]
                (out / f"{model}_{env}.json").write_text(json.dumps(recs, indent=1))
                print(json.dumps([{k: r[k] for k in ("seed", "reward_ratio_other_over_trained")}
                                  for r in recs]), flush=True)
    print(table(out))


if __name__ == "__main__":
    main()
