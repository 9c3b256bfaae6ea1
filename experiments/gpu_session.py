"""One batched GPU session: train, evaluate under faithful physics, benchmark; write records.

Usage (on the GPU machine): python experiments/gpu_session.py --out $OUT --steps train,bench
Each step is skipped once the time budget (--budget-s) is spent, so a lease is never wasted.
Everything lands under --out: run folders are packed into runs.tar.gz, bench records as JSON.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tarfile
import time
from pathlib import Path

import jax

from nervenet_jax import bench, checkpoint, evaluate
from nervenet_jax.runner import run_training
from nervenet_jax.train import TrainConfig


def pack(folder: Path, archive: Path) -> None:
    with tarfile.open(archive, "w:gz") as tar:
        tar.add(folder, arcname=folder.name)


def train_and_eval(cfg: TrainConfig, seeds: list[int], runs: Path, log: list, episodes: int,
                   targets: list[str], left) -> None:
    name = f"{cfg.model}-{cfg.env}-{cfg.profile}"
    out = runs / name
    t0 = time.perf_counter()
    res = run_training(cfg, seeds, out)
    rec = {"run": name, "config": cfg.to_dict(), "seeds": seeds, "compile_s": res["compile_s"],
           "wall_s": res["wall_s"], "device": jax.devices()[0].device_kind,
           "train_env_steps_per_s": cfg.num_iterations * cfg.steps_per_iteration * len(seeds)
           / res["wall_s"],
           "final_return": {str(s): v["final_return"] for s, v in res["seeds"].items()},
           "evaluations": []}
    print(json.dumps({k: v for k, v in rec.items() if k != "config"}), flush=True)
    log.append(rec)
    pack(runs, runs.parent / "runs.tar.gz")
    # The best seed, under faithful physics: one compile per target environment.
    ck = checkpoint.load(out / "best")
    for target in targets:
        if left() < 90:
            print("skipping evaluation on", target, "(budget)", flush=True)
            continue
        scheme = "mlpaa" if cfg.model == "mlp" and target != cfg.env else None
        t1 = time.perf_counter()
        ev = evaluate.evaluate(evaluate.policy_for(ck, target, scheme, "faithful"), episodes,
                               seed=100)
        ev.update(seed=res["best_seed"], eval_s=time.perf_counter() - t1)
        rec["evaluations"].append(ev)
        print(json.dumps(ev), flush=True)
    rec["total_s"] = time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--out", required=True)
    p.add_argument("--plan", default="snake")
    p.add_argument("--budget-s", type=float, default=520)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--bench", action="store_true", help="first run the CentipedeSix benchmark")
    args = p.parse_args()
    out = Path(args.out)
    runs = out / "runs"
    start = time.perf_counter()
    log: list = []
    print("device", jax.devices()[0].device_kind, flush=True)

    def left() -> float:
        return args.budget_s - (time.perf_counter() - start)

    plans = {
        "snake": [
            (TrainConfig(env="SnakeThree", model="nervenet", total_steps=25_000_000,
                         num_envs=1024, unroll_length=32, num_minibatches=8, update_epochs=4,
                         prop_steps=2, profile="fast"), [0, 1, 2],
             ["SnakeThree", "SnakeFour", "SnakeFive"]),
        ],
        "tiny": [
            (TrainConfig(env="SnakeThree", model="nervenet", total_steps=2048, num_envs=8,
                         unroll_length=16, prop_steps=2, profile="fast", max_episode_steps=20),
             [0, 1], ["SnakeThree", "SnakeFour"]),
        ],
        "centipede": [
            (TrainConfig(env="CentipedeSix", model="nervenet", total_steps=15_000_000,
                         num_envs=2048, unroll_length=32, num_minibatches=8, update_epochs=4,
                         prop_steps=2, profile="fast"), [0, 1, 2],
             ["CentipedeSix", "CentipedeEight", "CentipedeTen", "CpCentipedeEight"]),
        ],
    }
    for cfg, seeds, targets in plans.get(args.plan, []):
        if left() < 60:
            print("skipping", cfg.env, "(budget)", flush=True)
            continue
        train_and_eval(cfg, seeds, runs, log, args.episodes, targets, left)
        (out / f"train_{args.plan}.json").write_text(json.dumps(log, indent=1))
    if args.bench and left() > 0:
        plan = bench.BenchPlan(envs=("CentipedeSix",), models=("nervenet",),
                               profiles=("fast",), num_envs=(4096,), seeds=(1,), iterations=3)
        for rec in bench.run(plan, out / "bench"):
            print(json.dumps(rec), flush=True)
    if runs.exists():
        pack(runs, out / "runs.tar.gz")
        shutil.rmtree(runs)


if __name__ == "__main__":
    main()
