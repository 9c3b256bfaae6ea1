"""Where the time of the real training program goes, phase by phase, beside raw env stepping.

    python experiments/profile_train.py --env CentipedeSix --num-envs 4096

``experiments/profile_update.py`` times the network's passes on random inputs; this traces the
whole training program that ``nervenet-jax bench`` times (``train.make_train``, the same
settings as ``bench.run``) and the raw-stepping loop it is compared with, each once under
``jax.profiler``, and sums the device time of their ops by the ``jax.named_scope`` of each
training phase (``train.PHASES``: begin, policy, env_step, bootstrap_value, gae, shuffle,
loss_grad, optimizer, obs_stats). That answers what the benchmark's train/raw ratio cannot:
whether the physics costs the same per env step inside training as alone (the policy's
actions are not uniform noise), and which of the other phases fill the rest of an iteration.
Writes one JSON record (with the device) to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax

from nervenet_jax import bench
from nervenet_jax.train import PHASES, TrainConfig, make_setup, make_train


def _timed(fn, *args) -> float:
    """Wall seconds of one run after a warm-up run."""
    jax.block_until_ready(fn(*args))
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="CentipedeSix")
    p.add_argument("--model", default="nervenet")
    p.add_argument("--profile", default="fast")
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--unroll-length", type=int, default=32)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--raw-steps", type=int, default=64)
    p.add_argument("--prop-steps", type=int, default=2)
    p.add_argument("--message-passing", default="dense")
    p.add_argument("--matmul-precision", default="bf16x3")
    p.add_argument("--typed-matmul", default="gather")
    p.add_argument("--layout", default="node")
    p.add_argument("--weight-grad", default="dot")
    p.add_argument("--edge-direction", default="undirected")
    p.add_argument("--reset-pool", type=int, default=None, help="default: --num-envs")
    p.add_argument("--out", default="benchmarks/results/profile_train")
    args = p.parse_args()
    n, pool = args.num_envs, args.num_envs if args.reset_pool is None else args.reset_pool
    device = bench.device_name()

    raw_fn, raw_compile, mode = bench.raw_program(args.env, args.profile, n, args.raw_steps,
                                                  reset_pool=pool)
    key = jax.random.PRNGKey(1)
    raw_wall = _timed(raw_fn, key)
    raw_trace = bench.profile_scopes(raw_fn, key, scopes=PHASES)
    print(json.dumps({"raw_wall_s": raw_wall, "raw_trace": raw_trace}), flush=True)

    cfg = TrainConfig(env=args.env, model=args.model, num_envs=n,
                      unroll_length=args.unroll_length,
                      total_steps=n * args.unroll_length * args.iterations, profile=args.profile,
                      num_minibatches=4, update_epochs=4, prop_steps=args.prop_steps,
                      message_passing=args.message_passing,
                      matmul_precision=args.matmul_precision, typed_matmul=args.typed_matmul,
                      layout=args.layout, weight_grad=args.weight_grad,
                      edge_direction=args.edge_direction, reset_pool=pool)
    cfg.validate()
    train = make_train(cfg, None, make_setup(cfg))
    t0 = time.perf_counter()
    train_fn = jax.jit(train).lower(key).compile()
    train_compile = time.perf_counter() - t0
    train_wall = _timed(train_fn, key)
    train_trace = bench.profile_scopes(train_fn, key, scopes=PHASES)

    raw_steps = n * args.raw_steps
    train_steps = cfg.steps_per_iteration * cfg.num_iterations
    per_step = lambda trace, steps: trace["scopes"]["env_step"] / steps  # noqa: E731
    rec = {
        "device": device, "env": args.env, "model": args.model, "profile": args.profile,
        "num_envs": n, "unroll_length": args.unroll_length, "iterations": args.iterations,
        "raw_steps": args.raw_steps, "reset_pool": pool, "batch_mode": mode,
        "config": cfg.to_dict(),
        "raw_compile_s": raw_compile, "raw_wall_s": raw_wall,
        "raw_env_steps_per_s": raw_steps / raw_wall,
        "train_compile_s": train_compile, "train_wall_s": train_wall,
        "train_env_steps_per_s": train_steps / train_wall,
        "train_over_raw": (train_steps / train_wall) / (raw_steps / raw_wall),
        "env_step_s_per_env_step": {"raw": per_step(raw_trace, raw_steps),
                                    "train": per_step(train_trace, train_steps)},
        "train_phase_s_per_iteration": {k: v / cfg.num_iterations
                                        for k, v in train_trace["scopes"].items()},
        "raw_trace": raw_trace, "train_trace": train_trace,
        "jax": jax.__version__, "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = (f"{bench.device_slug(device)}_{args.env}_{args.model}_{args.profile}"
            f"_{args.message_passing}_t{args.prop_steps}_{args.matmul_precision}_{args.layout}"
            f"_{args.edge_direction}_n{n}.json")
    (out / name).write_text(json.dumps(rec, indent=1))
    print(json.dumps({k: rec[k] for k in ("train_over_raw", "env_step_s_per_env_step",
                                          "train_phase_s_per_iteration")}, indent=1),
          flush=True)


if __name__ == "__main__":
    main()
