"""Time to a walking agent: train a named recipe, then score every seed on its own body.

    python experiments/time_to_walk.py --recipe centipede-six [--set total_steps=6e6 ...]

A recipe is a set of training flags (``RECIPES``; ``--set name=value`` overrides any of them,
flag names with underscores). The clock starts before the training program is built and
stops when the last seed's final checkpoint is written, so ``wall_s`` holds the compile;
then each seed plays ``--episodes`` episodes under ``faithful`` physics on C MuJoCo
(evaluation seed 0, the protocol of every reward in ``docs/results.md``). The recipes leave
``physics_impl`` at ``auto``: MuJoCo Warp where it is installed on a GPU (``pip install -e
".[warp]"``), MJX's JAX step elsewhere. The record
(``benchmarks/results/time_to_walk/<device>_<recipe>_<physics_impl>.json``) holds ``recipe``,
``physics_impl``, ``wall_s``,
``compile_s``, ``eval_s``, ``reward_mean`` (over the seeds), ``seeds`` and each seed's reward,
the device and the versions; ``--target`` (default 2,500) says whether the mean reached it.
"""

from __future__ import annotations

import argparse
import importlib.metadata as meta
import json
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from nervenet_jax import TrainConfig, checkpoint
from nervenet_jax.bench import device_name, device_slug
from nervenet_jax.driver import run_training
from nervenet_jax.evaluate import evaluate, policy_for

OUT = Path("benchmarks/results/time_to_walk")

# The shipped CentipedeSix NerveNet's network and PPO settings (docs/results.md, Table 5.1)
# under `fast` physics; at 3M steps per seed its 8 seeds scored 2,257 on average (faithful,
# 100 episodes), so the recipe trains on to 6M.
RECIPES: dict[str, dict] = {
    "centipede-six": dict(
        env="CentipedeSix", model="nervenet", profile="fast", seeds=(0, 1, 2),
        total_steps=6_000_000, num_envs=256, unroll_length=8, num_minibatches=8,
        update_epochs=4, prop_steps=2, message_passing="dense", matmul_precision="bf16x3",
        edge_direction="directed", directed_kinds=("lefthip", "righthip", "ankle"),
        obs_norm="kind", reset_pool=256, checkpoint_every=1000),
}


def parse_set(items: list[str]) -> dict:
    """``name=value`` overrides: numbers as numbers, ``a,b`` as tuples (seeds, kinds)."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item!r}: write name=value, e.g. total_steps=6e6")
        parts = [_number(v) for v in value.split(",")] if "," in value else None
        out[name.strip().replace("-", "_")] = tuple(parts) if parts else _number(value)
    return out


def _number(text: str):
    for kind in (int, float):
        try:
            value = kind(text)
            return int(value) if kind is float and value.is_integer() else value
        except ValueError:
            pass
    return text


def run(recipe: str, overrides: dict, episodes: int, target: float, out_dir: Path) -> dict:
    """Train ``recipe`` with ``overrides``, score each seed, write and return the record."""
    if recipe not in RECIPES:
        raise SystemExit(f"unknown recipe {recipe!r}; known: {', '.join(RECIPES)}")
    flags = {**RECIPES[recipe], **overrides}
    if isinstance(flags.get("seeds"), int):
        flags["seeds"] = (flags["seeds"],)
    cfg = TrainConfig.from_flat(**flags).resolved()  # physics_impl auto: warp on a GPU
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_training(cfg, out=tmp)
        wall = time.perf_counter() - t0
        t1 = time.perf_counter()
        per_seed = {}
        for s in cfg.run.seeds:
            ckpt = checkpoint.load(Path(tmp) / f"seed{s}")
            ev = evaluate(policy_for(ckpt, profile="faithful"), episodes, backend="mujoco")
            per_seed[str(s)] = ev["reward_mean"]
        eval_s = time.perf_counter() - t1
    mean = float(np.mean(list(per_seed.values())))
    rec = {"recipe": recipe, "flags": {k: list(v) if isinstance(v, tuple) else v
                                       for k, v in flags.items()},
           "physics_impl": cfg.env.physics_impl, "device": device_name(), "wall_s": wall,
           "compile_s": res["compile_s"],
           "eval_s": eval_s, "reward_mean": mean, "reward_per_seed": per_seed,
           "seeds": list(cfg.run.seeds), "episodes": episodes,
           "evaluation": "faithful physics, C MuJoCo, evaluation seed 0",
           "env_steps_per_seed": cfg.num_iterations * cfg.steps_per_iteration,
           "target": target, "reached": mean >= target, "jax": jax.__version__,
           "mujoco_mjx": meta.version("mujoco-mjx")}
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{device_slug(rec['device'])}_{recipe}_{cfg.env.physics_impl}.json"
    path.write_text(json.dumps(rec, indent=1))
    print(f"{recipe}: {mean:.1f} over seeds {rec['seeds']} in {wall:.1f} s (compile "
          f"{res['compile_s']:.1f} s), evaluated in {eval_s:.1f} s -> {path}", file=sys.stderr)
    return rec


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--recipe", default="centipede-six", help=f"one of {', '.join(RECIPES)}")
    p.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                   help="override a recipe flag, e.g. total_steps=6e6 num_envs=1024")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--target", type=float, default=2500.0)
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    run(args.recipe, parse_set(args.set), args.episodes, args.target, args.out)


if __name__ == "__main__":
    main()
