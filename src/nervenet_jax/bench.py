"""Benchmarks: raw env stepping and end-to-end training throughput, as JSON records.

Each configuration (env, model, physics profile, batch size, number of seeds) gives one record
with the device name as the driver reports it. ``render`` turns a folder of records into the
tables of ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from nervenet_jax import driver, envs
from nervenet_jax.config import PerfConfig, TrainConfig
from nervenet_jax.train import Hyper, runs_batching

RECORDS = "benchmarks/results/throughput"


@dataclasses.dataclass(frozen=True)
class BenchPlan:
    envs: tuple[str, ...] = ("CentipedeSix",)
    models: tuple[str, ...] = ("nervenet",)
    profiles: tuple[str, ...] = ("fast",)
    physics_impls: tuple[str, ...] = ("jax",)
    num_envs: tuple[int, ...] = (256,)
    seeds: tuple[int, ...] = (1,)
    unroll_length: int = 32
    iterations: int = 3
    raw_steps: int = 64
    skip_train: bool = False
    batch_mode: str = "auto"
    prop_steps: int = 4
    message_passing: tuple[str, ...] = ("segment",)
    matmul_precision: tuple[str, ...] = ("float32",)
    typed_matmul: str = "gather"
    layout: str = PerfConfig.layout
    weight_grad: tuple[str, ...] = (PerfConfig.weight_grad,)
    prop_loop: tuple[str, ...] = (PerfConfig.prop_loop,)
    reset_pool: int = 0
    rk4_loop: tuple[str, ...] = (PerfConfig.rk4_loop,)
    iterations_per_call: int = 0
    devices: tuple[int, ...] = (1,)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> BenchPlan:
        split = lambda s: tuple(x for x in s.split(",") if x)  # noqa: E731
        return cls(envs=split(args.envs), models=split(args.models),
                   profiles=split(args.profiles), physics_impls=split(args.physics_impls),
                   num_envs=tuple(int(float(x)) for x in split(args.num_envs)),
                   seeds=tuple(int(x) for x in split(args.seeds)),
                   unroll_length=args.unroll_length, iterations=args.iterations,
                   raw_steps=args.raw_steps, skip_train=args.skip_train,
                   batch_mode=args.batch_mode, prop_steps=args.prop_steps,
                   message_passing=split(args.message_passing),
                   matmul_precision=split(args.matmul_precision),
                   typed_matmul=args.typed_matmul, layout=args.layout,
                   weight_grad=split(args.weight_grad), prop_loop=split(args.prop_loop),
                   reset_pool=args.reset_pool, rk4_loop=split(args.rk4_loop),
                   iterations_per_call=args.iterations_per_call,
                   devices=tuple(int(x) for x in split(args.devices)))


def add_bench_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--envs", default="CentipedeSix", help="comma-separated environments; "
                   "A+B+C: one program of several bodies (num_envs of each)")
    p.add_argument("--models", default="nervenet", help="comma-separated models")
    p.add_argument("--profiles", default="fast", help="comma-separated physics profiles")
    p.add_argument("--physics-impls", default="jax", help="comma-separated MJX "
                   "implementations: jax, warp (MuJoCo Warp; each timed in the same process)")
    p.add_argument("--num-envs", default="256", help="comma-separated batch sizes")
    p.add_argument("--seeds", default="1", help="comma-separated numbers of vmapped seeds")
    p.add_argument("--unroll-length", type=int, default=32)
    p.add_argument("--iterations", type=int, default=3, help="training iterations timed")
    p.add_argument("--raw-steps", type=int, default=64,
                   help="env steps timed for raw stepping (0: training only, no raw-stepping "
                   "compile)")
    p.add_argument("--skip-train", action="store_true", help="raw env stepping only")
    p.add_argument("--batch-mode", default="auto", choices=["auto", "vmap", "map"])
    p.add_argument("--prop-steps", type=int, default=4,
                   help="GNN propagation steps (the shipped checkpoints use 2)")
    p.add_argument("--message-passing", default="segment",
                   help="comma-separated GNN message passing: segment (segment-sum over edges), "
                   "dense (padded adjacency matmuls)")
    p.add_argument("--matmul-precision", default="float32",
                   help="comma-separated network matmul precisions: float32, bf16x3, bf16x6, bf16 "
                   "(TrainConfig.matmul_precision)")
    p.add_argument("--typed-matmul", default="gather",
                   help="how typed (per node / edge type) layers are computed: gather, select, "
                   "stack, group (TrainConfig.typed_matmul)")
    p.add_argument("--layout", default=PerfConfig.layout, choices=["batch", "node"],
                   help="memory layout of the GNN's node states: batch (..., N, H) or node "
                   "(N, B, H) (PerfConfig.layout)")
    p.add_argument("--weight-grad", default=PerfConfig.weight_grad,
                   help="comma-separated ways to compute matmul weight gradients: dot (one "
                   "matmul over the batch), split (chunks of rows, then a sum) "
                   "(PerfConfig.weight_grad)")
    p.add_argument("--prop-loop", default=PerfConfig.prop_loop,
                   help="comma-separated ways to loop the propagation steps: scan, unroll "
                   "(PerfConfig.prop_loop)")
    p.add_argument("--reset-pool", type=int, default=0,
                   help="restart finished episodes from a pool of this many initial states "
                   "(TrainConfig.reset_pool; 0: fresh resets)")
    p.add_argument("--rk4-loop", default=PerfConfig.rk4_loop,
                   help="comma-separated ways to step RK4 (the faithful profile): rolled (one "
                   "compiled force evaluation), mjx (mjx.step) (PerfConfig.rk4_loop); each is "
                   "timed as raw stepping and training")
    p.add_argument("--iterations-per-call", type=int, default=0, metavar="N",
                   help="time training as `train` runs it by default: calls of N iterations, "
                   "metrics read back after each (0: make_train's one program, no host "
                   "callbacks); compile_s then counts both programs of the calls")
    p.add_argument("--devices", default="1", help="comma-separated device counts training is "
                   "split over (--num-envs is then per device: N devices train N times the "
                   "envs); each count's record gives its scaling efficiency against one device")
    p.add_argument("--out", default=RECORDS, help="folder for the JSON records")
    p.add_argument("--render", metavar="RECORDS", default=None,
                   help="run nothing: render the records of this folder into --doc (a table "
                   "between markers) and a plot of throughput against batch size (--plot)")
    p.add_argument("--doc", default="docs/benchmarks.md", help="markdown file for --render")
    p.add_argument("--plot", default="docs/bench_throughput.png",
                   help="picture for --render ('' for none)")


def device_name() -> str:
    d = jax.devices()[0]
    return d.device_kind if d.platform != "cpu" else f"cpu ({platform.processor() or 'x86_64'})"


def device_slug(device: str) -> str:
    """The device name as used in record file names (``nvidia-h100-80gb-hbm3``)."""
    return "".join(c if c.isalnum() else "-" for c in device).strip("-").lower()


def peak_memory() -> int | None:
    stats = jax.devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use")


# Spans that enclose ops rather than being ones: XLA:CPU's executor and its markers, and the
# control-flow ops (a scan's ``while``) whose span covers their body's ops


def raw_program(env_name: str, profile: str, num_envs: int, steps: int,
                batch_mode: str = "auto", reset_pool: int = 0,
                rk4_loop: str = PerfConfig.rk4_loop, physics_impl: str = "jax"
                ) -> tuple[Any, float, str]:
    """The compiled raw-stepping loop (``fn(key) -> rewards``: ``steps`` env steps of
    ``num_envs`` envs under uniform random actions), its compile seconds and batching mode.
    ``env_name`` may name several bodies (``A+B``): ``num_envs`` of each, stepped one after
    another in the one loop, as a training program of those bodies steps them."""
    made = [envs.make(n, profile=profile, rk4_loop=rk4_loop, physics_impl=physics_impl)
            for n in env_name.split("+")]
    batcheds = [envs.Batched(envs.AutoReset(e), batch_mode) for e in made]

    def run(key):
        k_env, key = jax.random.split(key)
        with jax.named_scope("begin"):  # the scopes of train.PHASES
            begun = [b.begin(k, num_envs, reset_pool)
                     for b, k in zip(batcheds, jax.random.split(k_env, len(made)))]

        def body(carry, _):
            states, k = carry
            k, sub = jax.random.split(k)
            out = []
            for (b, e), s, (_, pool), kk in zip(zip(batcheds, made), states, begun,
                                                jax.random.split(sub, len(made))):
                a = jax.random.uniform(kk, (num_envs, e.action_size), minval=-1.0, maxval=1.0)
                with jax.named_scope("env_step"):
                    out.append(b.step(s, a, pool))
            return (tuple(out), k), jnp.stack([s.reward for s in out])

        (_, _), rewards = jax.lax.scan(body, (tuple(s for s, _ in begun), key), None,
                                       length=steps)
        return rewards

    t0 = time.perf_counter()
    fn = jax.jit(run).lower(jax.random.PRNGKey(0)).compile()
    return fn, time.perf_counter() - t0, batcheds[0].mode


def raw_stepping(env_name: str, profile: str, num_envs: int, steps: int,
                 batch_mode: str = "auto", reset_pool: int = 0,
                 rk4_loop: str = PerfConfig.rk4_loop, physics_impl: str = "jax"
                 ) -> dict[str, float]:
    """Env steps/s under uniform random actions, and the compile time of the stepping loop.

    ``reset_pool`` > 0: episodes restart from a pool of initial states, as in training with
    ``TrainConfig.reset_pool``.
    """
    fn, compile_s, mode = raw_program(env_name, profile, num_envs, steps, batch_mode,
                                      reset_pool, rk4_loop, physics_impl)
    jax.block_until_ready(fn(jax.random.PRNGKey(1)))  # warm
    t0 = time.perf_counter()
    jax.block_until_ready(fn(jax.random.PRNGKey(2)))
    wall = time.perf_counter() - t0
    bodies = len(env_name.split("+"))
    return {"raw_env_steps_per_s": bodies * num_envs * steps / wall, "raw_compile_s": compile_s,
            "batch_mode": mode, "reset_pool": reset_pool}


def training(config: TrainConfig, seeds: int, iterations_per_call: int = 0
             ) -> dict[str, float]:
    """End-to-end training steps/s (rollout + PPO update) and compile time, ``seeds`` at once.

    ``iterations_per_call`` > 0 times ``driver.compile_runs``'s calls (the CLI's default),
    metrics read back after every call; 0 times ``make_train``'s one program.
    """
    keys = jnp.stack([jax.random.PRNGKey(s) for s in range(seeds)])
    hyper = Hyper.per_run(config, seeds)
    batching = runs_batching()
    compiled = driver.compile_runs(config, (keys, hyper), iterations_per_call=iterations_per_call,
                                   batching=batching)
    compile_s = compiled.compile_s
    jax.block_until_ready(compiled.go().params)  # warm
    t0 = time.perf_counter()
    jax.block_until_ready(compiled.go().params)
    wall = time.perf_counter() - t0
    steps = config.num_iterations * config.steps_per_iteration * seeds * len(config.env.names)
    rec = {"train_env_steps_per_s": steps / wall, "compile_s": compile_s, "train_wall_s": wall}
    if iterations_per_call > 0:
        rec["iterations_per_call"] = min(iterations_per_call, config.num_iterations)
    if seeds > 1 and batching != "vmap":
        rec["runs_batching"] = batching  # seeds one after another (CPU)
    return rec


def run(plan: BenchPlan, out_dir: str | Path | None = RECORDS,
        progress: Callable[[str, dict], None] | None = None) -> list[dict]:
    """Every configuration of ``plan``; one JSON record each, written to ``out_dir``.

    ``progress(what, result)`` hears each raw-stepping result (``"raw"``, with the env,
    profile, batch and implementation) as soon as it is measured, before the training beside
    it compiles, and each finished record (``"record"``)."""
    records = []
    device = device_name()
    for env_name, impl in [(e, i) for e in plan.envs for i in plan.physics_impls]:
        for profile, rk4 in [(p, loop) for p in plan.profiles for loop in _rk4_loops(plan, p)]:
            for n in plan.num_envs:
                if plan.raw_steps > 0:
                    raw = raw_stepping(env_name, profile, n, plan.raw_steps, plan.batch_mode,
                                       plan.reset_pool, rk4 or PerfConfig.rk4_loop, impl)
                elif plan.skip_train:
                    raise ValueError("--skip-train with --raw-steps 0 measures nothing; give "
                                     "--raw-steps a positive number of env steps")
                else:  # training only: large agents, whose every compile is minutes
                    raw = {"raw_env_steps_per_s": None, "reset_pool": plan.reset_pool}
                if rk4 and impl == "jax":  # Warp steps RK4 by its own integrator
                    raw["rk4_loop"] = rk4
                raw["physics_impl"] = impl
                if progress is not None:
                    progress("raw", {"env": env_name, "profile": profile, "num_envs": n, **raw})
                models = () if plan.skip_train else plan.models
                if not models:
                    records.append(_record(device, env_name, "none", profile, n, 0, raw, {}))
                walls: dict[tuple, float] = {}  # (variant, seeds, devices) -> wall, steps/s
                speeds: dict[tuple, float] = {}
                variants = [(m, mp, prec, wg, loop) for m in models
                            for mp in (plan.message_passing if m != "mlp" else ("segment",))
                            for prec in plan.matmul_precision for wg in plan.weight_grad
                            for loop in (plan.prop_loop if m != "mlp" else plan.prop_loop[:1])]
                for v, s, d in [(v, s, d) for v in variants for s in plan.seeds
                                for d in plan.devices]:
                    model, mp, prec, wg, loop = v
                    cfg = TrainConfig.from_flat(
                        env=env_name.replace("+", ","), model=model, num_envs=n * d, devices=d,
                        unroll_length=plan.unroll_length,
                        total_steps=n * d * plan.unroll_length * plan.iterations,
                        profile=profile, batch_mode=plan.batch_mode, num_minibatches=4,
                        update_epochs=4, prop_steps=plan.prop_steps, message_passing=mp,
                        matmul_precision=prec, typed_matmul=plan.typed_matmul,
                        layout=plan.layout, weight_grad=wg, prop_loop=loop,
                        reset_pool=plan.reset_pool, rk4_loop=rk4 or PerfConfig.rk4_loop,
                        physics_impl=impl)
                    tr = training(cfg, s, plan.iterations_per_call)
                    walls[(v, s, d)] = tr["train_wall_s"]
                    speeds[(v, s, d)] = tr["train_env_steps_per_s"]
                    if d == 1 and s > 1 and (v, 1, 1) in walls:
                        tr["wall_ratio_vs_one_seed"] = tr["train_wall_s"] / walls[(v, 1, 1)]
                    if d > 1:
                        tr.update(devices=d, num_envs_per_device=n)
                        if (v, s, 1) in speeds:  # N devices against N times one device
                            tr["scaling_efficiency"] = speeds[(v, s, d)] / d / speeds[(v, s, 1)]
                    if raw["raw_env_steps_per_s"]:
                        tr["train_over_raw"] = tr["train_env_steps_per_s"] / s / d / \
                            raw["raw_env_steps_per_s"]
                    records.append(_record(device, env_name, model, profile, n * d, s, raw, tr,
                                           cfg))
                    if progress is not None:
                        progress("record", records[-1])
                    if out_dir is not None:
                        _write(records[-1], out_dir)
                if not models and out_dir is not None:
                    _write(records[-1], out_dir)
    return records


def _rk4_loops(plan: BenchPlan, profile: str) -> tuple[str | None, ...]:
    """The RK4 loops to time under ``profile`` (``(None,)`` where it does not integrate with
    RK4: the loop does not matter there). A profile without an integrator keeps the MJCF's,
    RK4 for every agent here."""
    if envs.PROFILES[profile].integrator not in (None, "rk4"):
        return (None,)
    return plan.rk4_loop


def _record(device: str, env: str, model: str, profile: str, n: int, seeds: int,
            raw: dict, tr: dict, cfg: TrainConfig | None = None) -> dict[str, Any]:
    rec = {"device": device, "env": env, "model": model, "profile": profile, "num_envs": n,
           "seeds": seeds, **raw, **tr, "peak_memory_bytes": peak_memory(),
           "jax": jax.__version__, "mujoco_mjx": _version("mujoco-mjx"),
           "time": time.strftime("%Y-%m-%dT%H:%M:%S")}
    if cfg is not None:
        flat = cfg.flat()
        rec.update({k: flat[k] for k in ("unroll_length", "update_epochs", "num_minibatches",
                                         "matmul_precision")})
        if len(cfg.env.names) > 1:
            rec["bodies"] = list(cfg.env.names)
        if cfg.network.model != "mlp":
            rec.update({k: flat[k] for k in ("prop_steps", "message_passing", "typed_matmul",
                                             "layout", "prop_loop")})  # absent: scan
        if flat["weight_grad"] != "dot":
            rec["weight_grad"] = flat["weight_grad"]
    return rec


def _version(package: str) -> str | None:
    """The installed version of ``package`` (None if it is not installed as a distribution)."""
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def variant(record: dict) -> str:
    """The settings a record differs in from the bench defaults, e.g. ``dense_t2_bf16x3``."""
    parts = []
    if record.get("message_passing", "segment") != "segment":
        parts.append(record["message_passing"])
    if record.get("prop_steps", 4) != 4:
        parts.append(f"t{record['prop_steps']}")
    if record.get("matmul_precision", "float32") != "float32":
        parts.append(record["matmul_precision"])
    if record.get("typed_matmul", "gather") != "gather":
        parts.append(record["typed_matmul"])
    if record.get("layout", "batch") != "batch":
        parts.append(record["layout"])
    if record.get("weight_grad", "dot") != "dot":
        parts.append(f"wgrad_{record['weight_grad']}")
    if record.get("prop_loop", "scan") != "scan":
        parts.append(record["prop_loop"])
    if record.get("reset_pool"):
        parts.append(f"pool{record['reset_pool']}")
    if record.get("rk4_loop") == "rolled":  # records without it: mjx.step
        parts.append("rolled")
    if record.get("iterations_per_call"):  # the CLI's calls, not make_train's one program
        parts.append(f"calls{record['iterations_per_call']}")
    if record.get("physics_impl", "jax") != "jax":
        parts.append(record["physics_impl"])
    if record.get("batch_mode") == "map":  # envs one at a time (deep bodies on CPU)
        parts.append("map")
    if record.get("devices", 1) > 1:
        parts.append(f"d{record['devices']}")
    return "_".join(parts)


def _write(record: dict, out_dir: str | Path) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dev = device_slug(record["device"])
    v = variant(record)
    env = record["env"].replace("+", "_")  # a program of several bodies: A_B_C
    name = (f"{dev}_{env}_{record['model']}{'_' + v if v else ''}_"
            f"{record['profile']}_n{record['num_envs']}_s{record['seeds']}.json")
    path = out / name
    path.write_text(json.dumps(record, indent=1))
    return path
