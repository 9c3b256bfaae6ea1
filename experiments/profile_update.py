"""Where a training iteration's non-physics time goes: the policy's forward passes of a rollout
and the PPO update, timed apart from MJX, for each network variant.

    python experiments/profile_update.py --env CentipedeSix --num-envs 4096 \
        --variants segment:4:float32,dense:4:float32,segment:2:float32,dense:2:bf16x3

A variant is ``message_passing:prop_steps:matmul_precision[:typed:layout:wgrad:loop]`` (the
typed matmul defaults to gather, the layout to batch, the weight gradient to dot, the
propagation loop to scan; e.g. ``dense:2:bf16x3:gather:node:split`` or
``senders:2:bf16x3:gather:node:dot:unroll``). For each, on random inputs of the env's observation
size (no physics is compiled, so each program compiles in seconds):

- ``forward_s``: ``unroll_length`` policy steps (``net.apply`` and action sampling) over
  ``num_envs`` observations, what a rollout adds to the physics;
- ``update_s``: one iteration's PPO update (``train.make_sgd``: ``update_epochs`` x
  ``num_minibatches`` gradient steps over ``num_envs * unroll_length`` samples).

With ``--raw`` it also times raw env stepping at the same batch (``bench.raw_stepping``) and
estimates train/raw = physics / (physics + forward + update) per variant. Writes one JSON
record per variant (with the device) to ``--out``. With ``--trace`` each record also holds
the update's time per HLO op from a ``jax.profiler`` trace (``update_trace``: the 25 largest,
with their share of the traced device time), and the compiled update's HLO is written beside it
(``update_<variant>.hlo.txt.gz``) to look the op names up in.
"""

from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import statistics
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from nervenet_jax import bench
from nervenet_jax.models import distribution
from nervenet_jax.ppo.losses import Batch
from nervenet_jax.train import (
    Hyper,
    TrainConfig,
    TrainState,
    make_optimizer,
    make_setup,
    make_sgd,
)


def _time(fn, *args, repeats: int = 3) -> tuple[float, float, Any]:
    """(compile seconds, median seconds of ``repeats`` runs after a warm-up, compiled fn)."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    return compile_s, statistics.median(runs), compiled


def trace(compiled, *args, top: int = 25) -> dict[str, Any]:
    """``bench.trace_ops`` of one run of ``compiled(*args)`` under ``jax.profiler``."""
    return bench.traced_run(compiled, *args, summarise=lambda f: bench.trace_ops(f, top))


def profile(cfg: TrainConfig, repeats: int = 3, hlo_dir: Path | None = None,
            with_trace: bool = False) -> dict[str, Any]:
    """Forward-pass and update seconds of one iteration of ``cfg`` (random inputs).

    ``with_trace``: also the update's time per HLO op from a profiler trace
    (``update_trace``); ``hlo_dir``: write the compiled update's HLO there (gzip), to look
    the traced op names up in.
    """
    setup = make_setup(cfg)
    net = setup.network
    act_mask = setup.padded.act_mask.astype(jnp.float32)
    n_obs, n_act = setup.padded.observation_size, int(act_mask.shape[0])
    optimizer = make_optimizer(cfg)
    sgd = make_sgd(cfg, net, act_mask, optimizer)
    params = net.init(jax.random.PRNGKey(0))
    k_obs, k_act, k_adv = jax.random.split(jax.random.PRNGKey(1), 3)
    obs = jax.random.normal(k_obs, (cfg.unroll_length, cfg.num_envs, n_obs))

    def forward(params, obs, key):
        def step(key, o):
            key, sub = jax.random.split(key)
            mean, log_std, value = net.apply(params, o)
            a = distribution.sample(sub, mean, log_std)
            return key, (a, distribution.log_prob(a, mean, log_std, act_mask), value)

        return jax.lax.scan(step, key, obs)[1]

    fwd_compile, fwd_s, _ = _time(forward, params, obs, k_act, repeats=repeats)
    n = cfg.steps_per_iteration
    mean, log_std, _ = net.apply(params, obs[0, :1])
    batch = Batch(obs.reshape(n, n_obs), jax.random.normal(k_act, (n, n_act)) * act_mask,
                  jnp.zeros(n), jnp.broadcast_to(mean[0], (n, n_act)),
                  jnp.broadcast_to(log_std[0], (n, n_act)), jax.random.normal(k_adv, (n,)),
                  jax.random.normal(k_adv, (n,)))
    ts = TrainState(params, optimizer.init(params), None, None, jax.random.PRNGKey(2),
                    jnp.float32(cfg.kl_coef), jnp.float32(cfg.learning_rate), jnp.int32(0))
    hyper = Hyper.from_config(cfg)
    upd_compile, upd_s, update = _time(lambda ts, b: sgd(ts, b, hyper)[0].params, ts, batch,
                                       repeats=repeats)
    rec: dict[str, Any] = {"forward_s": fwd_s, "forward_compile_s": fwd_compile,
                           "update_s": upd_s, "update_compile_s": upd_compile}
    if with_trace:
        rec["update_trace"] = trace(update, ts, batch)
    if hlo_dir is not None:
        hlo_dir.mkdir(parents=True, exist_ok=True)
        rec["update_hlo"] = str(hlo_dir / f"update_{variant_name(cfg)}.hlo.txt.gz")
        with gzip.open(rec["update_hlo"], "wt") as f:
            f.write(update.as_text())
    return rec


def variant_name(cfg: TrainConfig) -> str:
    """``dense_t2_bf16x3`` (plus ``_select`` etc. for a typed matmul other than gather and
    ``_node`` for the node-major layout)."""
    suffix = "" if cfg.typed_matmul == "gather" else f"_{cfg.typed_matmul}"
    suffix += "" if cfg.layout == "batch" else f"_{cfg.layout}"
    suffix += "" if cfg.weight_grad == "dot" else f"_wgrad_{cfg.weight_grad}"
    suffix += "" if cfg.prop_loop == "scan" else f"_{cfg.prop_loop}"
    return f"{cfg.message_passing}_t{cfg.prop_steps}_{cfg.matmul_precision}{suffix}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="CentipedeSix")
    p.add_argument("--model", default="nervenet")
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--unroll-length", type=int, default=32)
    p.add_argument("--num-minibatches", type=int, default=4)
    p.add_argument("--update-epochs", type=int, default=4)
    p.add_argument("--variants", default="segment:4:float32,dense:4:float32,segment:2:float32,"
                   "dense:2:float32,segment:2:bf16x3,dense:2:bf16x3")
    p.add_argument("--raw", action="store_true", help="also time raw env stepping (fast)")
    p.add_argument("--trace", action="store_true",
                   help="also trace one update with jax.profiler: its time per HLO op "
                   "(update_trace in the record) and the compiled HLO (gzip) beside it")
    p.add_argument("--out", default="benchmarks/results/profile")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    device = bench.device_name()
    base = TrainConfig(env=args.env, model=args.model, num_envs=args.num_envs,
                       unroll_length=args.unroll_length, num_minibatches=args.num_minibatches,
                       update_epochs=args.update_epochs, profile="fast")
    raw = {}
    if args.raw:
        raw = bench.raw_stepping(args.env, "fast", args.num_envs, args.unroll_length)
        raw["physics_s"] = base.steps_per_iteration / raw["raw_env_steps_per_s"]
        print(json.dumps(raw), flush=True)
    for spec in args.variants.split(","):
        mp, steps, prec, *rest = spec.split(":")
        typed, layout, wgrad, loop = (rest + ["gather", "batch", "dot", "scan"][len(rest):])[:4]
        cfg = dataclasses.replace(base, message_passing=mp, prop_steps=int(steps),
                                  matmul_precision=prec, typed_matmul=typed, layout=layout,
                                  weight_grad=wgrad, prop_loop=loop)
        cfg.validate()
        rec = {"device": device, "env": args.env, "model": args.model,
               "num_envs": args.num_envs, "unroll_length": args.unroll_length,
               "num_minibatches": args.num_minibatches, "update_epochs": args.update_epochs,
               "message_passing": mp, "prop_steps": int(steps), "matmul_precision": prec,
               "typed_matmul": typed, "layout": layout, "weight_grad": wgrad,
               "prop_loop": loop,
               **profile(cfg, hlo_dir=out if args.trace else None, with_trace=args.trace),
               **raw, "jax": jax.__version__,
               "time": time.strftime("%Y-%m-%dT%H:%M:%S")}
        if raw:
            rec["estimated_train_over_raw"] = raw["physics_s"] / (
                raw["physics_s"] + rec["forward_s"] + rec["update_s"])
        name = (f"{bench.device_slug(device)}_{args.env}_{args.model}_{variant_name(cfg)}"
                f"_n{args.num_envs}.json")
        (out / name).write_text(json.dumps(rec, indent=1))
        print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
