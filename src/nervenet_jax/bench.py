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
import os
import platform
import re
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from nervenet_jax import envs
from nervenet_jax.train import (
    Hyper,
    TrainConfig,
    compile_in_calls,
    make_setup,
    make_train,
    over_runs,
    runs_batching,
)


@dataclasses.dataclass(frozen=True)
class BenchPlan:
    envs: tuple[str, ...] = ("CentipedeSix",)
    models: tuple[str, ...] = ("nervenet",)
    profiles: tuple[str, ...] = ("fast",)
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
    layout: str = TrainConfig.layout
    weight_grad: tuple[str, ...] = (TrainConfig.weight_grad,)
    prop_loop: tuple[str, ...] = (TrainConfig.prop_loop,)
    reset_pool: int = 0
    rk4_loop: tuple[str, ...] = (TrainConfig.rk4_loop,)
    iterations_per_call: int = 0

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> BenchPlan:
        split = lambda s: tuple(x for x in s.split(",") if x)  # noqa: E731
        return cls(envs=split(args.envs), models=split(args.models),
                   profiles=split(args.profiles),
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
                   iterations_per_call=args.iterations_per_call)


def add_bench_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--envs", default="CentipedeSix", help="comma-separated environments")
    p.add_argument("--models", default="nervenet", help="comma-separated models")
    p.add_argument("--profiles", default="fast", help="comma-separated physics profiles")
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
    p.add_argument("--layout", default=TrainConfig.layout, choices=["batch", "node"],
                   help="memory layout of the GNN's node states: batch (..., N, H) or node "
                   "(N, B, H) (TrainConfig.layout)")
    p.add_argument("--weight-grad", default=TrainConfig.weight_grad,
                   help="comma-separated ways to compute matmul weight gradients: dot (one "
                   "matmul over the batch), split (chunks of rows, then a sum) "
                   "(TrainConfig.weight_grad)")
    p.add_argument("--prop-loop", default=TrainConfig.prop_loop,
                   help="comma-separated ways to loop the propagation steps: scan, unroll "
                   "(TrainConfig.prop_loop)")
    p.add_argument("--reset-pool", type=int, default=0,
                   help="restart finished episodes from a pool of this many initial states "
                   "(TrainConfig.reset_pool; 0: fresh resets)")
    p.add_argument("--rk4-loop", default=TrainConfig.rk4_loop,
                   help="comma-separated ways to step RK4 (the faithful profile): rolled (one "
                   "compiled force evaluation), mjx (mjx.step) (TrainConfig.rk4_loop); each is "
                   "timed as raw stepping and training")
    p.add_argument("--iterations-per-call", type=int, default=0, metavar="N",
                   help="time training as `train` runs it by default: calls of N iterations, "
                   "metrics read back after each (0: make_train's one program, no host "
                   "callbacks); compile_s then counts both programs of the calls")
    p.add_argument("--out", default="benchmarks/results", help="folder for the JSON records")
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
_EXECUTOR_EVENTS = ("ThunkExecutor", "end: ", "while.", "conditional.")


def trace_ops(xplane: str | Path, top: int = 25) -> dict[str, Any]:
    """Time per op name in a ``jax.profiler`` trace file (``*.xplane.pb``), largest first:
    ``op_times`` of the file's planes."""
    from jax.profiler import ProfileData

    return op_times(ProfileData.from_file(str(xplane)).planes, top)


def _hlo_op(event: Any) -> str | None:
    """The ``hlo_op`` stat of a trace event (the HLO instruction a GPU kernel ran), if any."""
    return next((str(v) for k, v in event.stats if k == "hlo_op"), None)


def op_times(planes: Sequence[Any], top: int = 25) -> dict[str, Any]:
    """Time per op name over the planes of a ``jax.profiler`` trace (``ProfileData.planes``).

    On a GPU the device planes' "XLA Ops" lines are summed (each event one launched HLO op or
    fusion, named as in the compiled HLO). A trace without those derived lines (what
    ``ProfileData.from_file`` gives for a raw device trace) has the kernels on its stream lines
    instead: each kernel event that carries an ``hlo_op`` stat is counted under that op, and
    stream events without one (copies) under their own names. Without device planes (a CPU) the
    host threads that run XLA are summed, leaving out the Python thread. Spans that enclose ops
    (the CPU executor's, ``while`` and ``conditional``) are not counted, so no time is counted
    twice. Returns ``{"plane", "source", "lines", "total_s", "ops": [{"name", "total_s",
    "count", "share"}], "kinds": [...]}``: ``source`` says which events were summed, ``lines``
    each summed plane's line names with their event counts, ``ops`` the ``top`` largest ops,
    and ``kinds`` the same summed over op kinds (the name without its trailing number:
    ``loop_fusion``, ``dot``).
    """
    # (plane name, [(line name, [events])]): the trace's views are iterated more than once
    planes_ = [(pl.name, [(ln.name, list(ln.events)) for ln in pl.lines]) for pl in planes]
    device = [pl for pl in planes_ if pl[0].startswith("/device:")]
    if any(name == "XLA Ops" and evs for _, lines in device for name, evs in lines):
        source, chosen = "XLA Ops lines", device
        pick = lambda line: line == "XLA Ops"  # noqa: E731
        name_of = lambda ev: ev.name  # noqa: E731
    elif device:
        source, chosen = "kernels on stream lines, by hlo_op", device
        pick = lambda line: line.startswith("Stream")  # noqa: E731
        name_of = lambda ev: _hlo_op(ev) or ev.name  # noqa: E731
    else:
        source, chosen = "host threads", [pl for pl in planes_ if pl[0] == "/host:CPU"]
        pick = lambda line: line != "python"  # noqa: E731
        name_of = lambda ev: ev.name  # noqa: E731
    totals: dict[str, list[float]] = {}
    for _, lines in chosen:
        for line, events in lines:
            if not pick(line):
                continue
            for ev in events:
                if ev.name.startswith(_EXECUTOR_EVENTS):
                    continue
                t = totals.setdefault(name_of(ev), [0.0, 0])
                t[0] += ev.duration_ns * 1e-9
                t[1] += 1
    total = sum(t for t, _ in totals.values())
    kinds: dict[str, list[float]] = {}
    for name, (t, c) in totals.items():
        k = kinds.setdefault(re.sub(r"[._-]?\d+$", "", name), [0.0, 0])
        k[0] += t
        k[1] += c

    def rows(table: dict[str, list[float]]) -> list[dict[str, Any]]:
        best = sorted(table.items(), key=lambda kv: -kv[1][0])[:top]
        return [{"name": k, "total_s": t, "count": c, "share": t / total if total else 0.0}
                for k, (t, c) in best]

    lines = {f"{plane}|{line}": len(evs) for plane, lines_ in chosen for line, evs in lines_}
    return {"plane": ",".join(plane for plane, _ in chosen), "source": source, "lines": lines,
            "total_s": total, "ops": rows(totals), "kinds": rows(kinds)}


def hlo_op_names(hlo_text: str) -> dict[str, str]:
    """Each instruction of a compiled module's HLO text mapped to its ``op_name`` metadata (the
    JAX name stack); a fusion without its own takes the most common one of its fused ops."""
    own: dict[str, str] = {}
    calls: dict[str, str] = {}
    in_comp: dict[str, list[str]] = {}
    comp = ""
    for line in hlo_text.splitlines():
        if line and not line[0].isspace() and line.rstrip().endswith("{"):
            head = re.match(r"(?:ENTRY\s+)?%?([\w.\-]+)", line)
            comp = head.group(1) if head else ""
            continue
        m = re.match(r"\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=", line)
        if not m:
            continue
        op = re.search(r'op_name="([^"]*)"', line)
        callee = re.search(r"calls=%?([\w.\-]+)", line)
        if op:
            own[m.group(1)] = op.group(1)
            in_comp.setdefault(comp, []).append(op.group(1))
        if callee:
            calls[m.group(1)] = callee.group(1)
    names = dict(own)
    for instr, callee in calls.items():
        if instr not in names and in_comp.get(callee):
            ops = in_comp[callee]
            names[instr] = max(set(ops), key=ops.count)
    return names


def _scope_of(op_name: str, scopes: Sequence[str]) -> tuple[str | None, bool]:
    """The innermost of ``scopes`` in a name stack, and whether it sits under a ``transpose``
    (a backward pass)."""
    for part in reversed(op_name.split("/")):
        words = re.findall(r"[\w\-]+", part)
        for scope in scopes:
            if scope in words:
                return scope, "transpose" in words
    return None, False


def trace_scopes(xplane: str | Path, hlo_text: str, scopes: Sequence[str],
                 top: int = 15) -> dict[str, Any]:
    """Device time of a ``jax.profiler`` trace summed by ``jax.named_scope`` (``scopes``, e.g.
    ``train.PHASES``): each traced op is looked up in the program's HLO text (``hlo_op_names``).

    Returns ``{"total_s", "scopes": {scope: s}, "backward_s": {scope: s}, "unscoped_s",
    "unscoped_ops": [{"name", "op_name", "total_s"}], "unresolved_s"}``: ``backward_s`` is
    the part of each scope under a ``transpose`` (autodiff's backward pass); ``unscoped`` ops
    have a name stack outside every scope; ``unresolved`` ones are missing from the HLO.
    """
    totals = trace_ops(xplane, top=10 ** 9)["ops"]
    names = hlo_op_names(hlo_text)
    by_scope = {s: 0.0 for s in scopes}
    backward = {s: 0.0 for s in scopes}
    unscoped: dict[str, list] = {}
    unresolved = 0.0
    for row in totals:
        op_name = names.get(row["name"].lstrip("%"))
        if op_name is None:
            unresolved += row["total_s"]
            continue
        scope, is_backward = _scope_of(op_name, scopes)
        if scope is None:
            entry = unscoped.setdefault(row["name"], [op_name, 0.0])
            entry[1] += row["total_s"]
            continue
        by_scope[scope] += row["total_s"]
        if is_backward:
            backward[scope] += row["total_s"]
    rest = sorted(unscoped.items(), key=lambda kv: -kv[1][1])
    return {"total_s": sum(r["total_s"] for r in totals), "scopes": by_scope,
            "backward_s": {k: v for k, v in backward.items() if v},
            "unscoped_s": sum(v[1] for _, v in rest),
            "unscoped_ops": [{"name": k, "op_name": v[0], "total_s": v[1]}
                             for k, v in rest[:top]],
            "unresolved_s": unresolved}


def traced_run(compiled: Any, *args: Any,
               summarise: Callable[[Path], dict[str, Any]]) -> dict[str, Any]:
    """``summarise(trace file)`` of one run of ``compiled(*args)`` under ``jax.profiler`` (the
    trace lives in a temporary folder), with the wall seconds of that run as ``traced_wall_s``."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        with jax.profiler.trace(tmp):
            jax.block_until_ready(compiled(*args))
        wall = time.perf_counter() - t0
        files = sorted(Path(tmp).rglob("*.xplane.pb"))
        if not files:
            raise RuntimeError(f"jax.profiler wrote no trace under {tmp}")
        return dict(summarise(files[0]), traced_wall_s=wall)


def profile_scopes(compiled: Any, *args: Any, scopes: Sequence[str],
                   top: int = 15) -> dict[str, Any]:
    """``trace_scopes`` of one run of a compiled program (``jax.jit(f).lower(...).compile()``)."""
    hlo = compiled.as_text()
    return traced_run(compiled, *args,
                      summarise=lambda f: trace_scopes(f, hlo, scopes, top))


def raw_program(env_name: str, profile: str, num_envs: int, steps: int,
                batch_mode: str = "auto", reset_pool: int = 0,
                rk4_loop: str = TrainConfig.rk4_loop) -> tuple[Any, float, str]:
    """The compiled raw-stepping loop (``fn(key) -> rewards``: ``steps`` env steps of
    ``num_envs`` envs under uniform random actions), its compile seconds and batching mode."""
    env = envs.make(env_name, profile=profile, rk4_loop=rk4_loop)
    batched = envs.Batched(envs.AutoReset(env), batch_mode)

    def run(key):
        k_env, key = jax.random.split(key)
        with jax.named_scope("begin"):  # the scopes of train.PHASES
            state, pool = batched.begin(k_env, num_envs, reset_pool)

        def body(carry, _):
            s, k = carry
            k, sub = jax.random.split(k)
            a = jax.random.uniform(sub, (num_envs, env.action_size), minval=-1.0, maxval=1.0)
            with jax.named_scope("env_step"):
                s = batched.step(s, a, pool)
            return (s, k), s.reward

        (_, _), rewards = jax.lax.scan(body, (state, key), None, length=steps)
        return rewards

    t0 = time.perf_counter()
    fn = jax.jit(run).lower(jax.random.PRNGKey(0)).compile()
    return fn, time.perf_counter() - t0, batched.mode


def raw_stepping(env_name: str, profile: str, num_envs: int, steps: int,
                 batch_mode: str = "auto", reset_pool: int = 0,
                 rk4_loop: str = TrainConfig.rk4_loop) -> dict[str, float]:
    """Env steps/s under uniform random actions, and the compile time of the stepping loop.

    ``reset_pool`` > 0: episodes restart from a pool of initial states, as in training with
    ``TrainConfig.reset_pool``.
    """
    fn, compile_s, mode = raw_program(env_name, profile, num_envs, steps, batch_mode,
                                      reset_pool, rk4_loop)
    jax.block_until_ready(fn(jax.random.PRNGKey(1)))  # warm
    t0 = time.perf_counter()
    jax.block_until_ready(fn(jax.random.PRNGKey(2)))
    wall = time.perf_counter() - t0
    return {"raw_env_steps_per_s": num_envs * steps / wall, "raw_compile_s": compile_s,
            "batch_mode": mode, "reset_pool": reset_pool}


def training(config: TrainConfig, seeds: int, iterations_per_call: int = 0
             ) -> dict[str, float]:
    """End-to-end training steps/s (rollout + PPO update) and compile time, ``seeds`` at once.

    ``iterations_per_call`` > 0 times the host loop of ``train.compile_in_calls`` (the CLI's
    default), metrics read back after every call; 0 times ``make_train``'s one program.
    """
    setup = make_setup(config)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in range(seeds)])
    hyper = Hyper.per_run(config, seeds)
    batching = runs_batching()
    t0 = time.perf_counter()
    if iterations_per_call > 0:
        loop = compile_in_calls(config, iterations_per_call, (keys, hyper),
                                lambda *a, **k: None, setup=setup, batching=batching)
        go = lambda: loop().params  # noqa: E731
    else:
        fn = jax.jit(over_runs(make_train(config, None, setup), batching)).lower(
            keys, hyper).compile()
        go = lambda: fn(keys, hyper)  # noqa: E731
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(go())  # warm
    t0 = time.perf_counter()
    jax.block_until_ready(go())
    wall = time.perf_counter() - t0
    steps = config.num_iterations * config.steps_per_iteration * seeds
    rec = {"train_env_steps_per_s": steps / wall, "compile_s": compile_s, "train_wall_s": wall}
    if iterations_per_call > 0:
        rec["iterations_per_call"] = min(iterations_per_call, config.num_iterations)
    if seeds > 1 and batching != "vmap":
        rec["runs_batching"] = batching  # seeds one after another (CPU)
    return rec


def run(plan: BenchPlan, out_dir: str | Path | None = "benchmarks/results") -> list[dict]:
    """Every configuration of ``plan``; one JSON record each, written to ``out_dir``."""
    records = []
    device = device_name()
    for env_name in plan.envs:
        for profile, rk4 in [(p, loop) for p in plan.profiles for loop in _rk4_loops(plan, p)]:
            for n in plan.num_envs:
                if plan.raw_steps > 0:
                    raw = raw_stepping(env_name, profile, n, plan.raw_steps, plan.batch_mode,
                                       plan.reset_pool, rk4 or TrainConfig.rk4_loop)
                elif plan.skip_train:
                    raise ValueError("--skip-train with --raw-steps 0 measures nothing; give "
                                     "--raw-steps a positive number of env steps")
                else:  # training only: large agents, whose every compile is minutes
                    raw = {"raw_env_steps_per_s": None, "reset_pool": plan.reset_pool}
                if rk4:
                    raw["rk4_loop"] = rk4
                models = () if plan.skip_train else plan.models
                if not models:
                    records.append(_record(device, env_name, "none", profile, n, 0, raw, {}))
                one_seed_wall: dict[tuple[str, ...], float] = {}
                variants = [(m, mp, prec, wg, loop) for m in models
                            for mp in (plan.message_passing if m != "mlp" else ("segment",))
                            for prec in plan.matmul_precision for wg in plan.weight_grad
                            for loop in (plan.prop_loop if m != "mlp" else plan.prop_loop[:1])]
                for model, mp, prec, wg, loop in variants:
                    for s in plan.seeds:
                        cfg = TrainConfig(env=env_name, model=model, num_envs=n,
                                          unroll_length=plan.unroll_length,
                                          total_steps=n * plan.unroll_length * plan.iterations,
                                          profile=profile, batch_mode=plan.batch_mode,
                                          num_minibatches=4, update_epochs=4,
                                          prop_steps=plan.prop_steps, message_passing=mp,
                                          matmul_precision=prec,
                                          typed_matmul=plan.typed_matmul,
                                          layout=plan.layout, weight_grad=wg,
                                          prop_loop=loop, reset_pool=plan.reset_pool,
                                          rk4_loop=rk4 or TrainConfig.rk4_loop)
                        tr = training(cfg, s, plan.iterations_per_call)
                        if s == 1:
                            one_seed_wall[(model, mp, prec, wg, loop)] = tr["train_wall_s"]
                        if s > 1 and (model, mp, prec, wg, loop) in one_seed_wall:
                            tr["wall_ratio_vs_one_seed"] = (
                                tr["train_wall_s"] / one_seed_wall[(model, mp, prec, wg, loop)])
                        if raw["raw_env_steps_per_s"]:
                            tr["train_over_raw"] = tr["train_env_steps_per_s"] / s / \
                                raw["raw_env_steps_per_s"]
                        records.append(_record(device, env_name, model, profile, n, s, raw, tr,
                                               cfg))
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
        rec["unroll_length"] = cfg.unroll_length
        rec["update_epochs"] = cfg.update_epochs
        rec["num_minibatches"] = cfg.num_minibatches
        rec["matmul_precision"] = cfg.matmul_precision
        if cfg.model != "mlp":
            rec["prop_steps"] = cfg.prop_steps
            rec["message_passing"] = cfg.message_passing
            rec["typed_matmul"] = cfg.typed_matmul
            rec["layout"] = cfg.layout
            rec["prop_loop"] = cfg.prop_loop  # records without it (before session 39): scan
        if cfg.weight_grad != "dot":
            rec["weight_grad"] = cfg.weight_grad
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
    if record.get("rk4_loop") == "rolled":  # records without it (before session 45): mjx.step
        parts.append("rolled")
    if record.get("iterations_per_call"):  # the CLI's calls, not make_train's one program
        parts.append(f"calls{record['iterations_per_call']}")
    if record.get("batch_mode") == "map":  # envs one at a time (deep bodies on CPU)
        parts.append("map")
    return "_".join(parts)


def _write(record: dict, out_dir: str | Path) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dev = device_slug(record["device"])
    v = variant(record)
    name = (f"{dev}_{record['env']}_{record['model']}{'_' + v if v else ''}_"
            f"{record['profile']}_n{record['num_envs']}_s{record['seeds']}.json")
    path = out / name
    path.write_text(json.dumps(record, indent=1))
    return path


def load_records(folder: str | Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(Path(folder).glob("*.json"))]


def is_record(obj: Any) -> bool:
    """Whether ``obj`` is a throughput record (of ``run`` or ``experiments/bench_env.py``)."""
    return (isinstance(obj, dict) and all(k in obj for k in ("device", "env", "num_envs"))
            and ("train_env_steps_per_s" in obj or "raw_env_steps_per_s" in obj))


def bench_records(folder: str | Path) -> list[dict]:
    """The throughput records among a folder's JSON files, sorted for the tables.

    Other JSON files there (run summaries, zero-shot tables) are skipped.
    """
    recs = [r for r in load_records(folder) if is_record(r)]
    return sorted(recs, key=lambda r: (r["device"], r["env"], r.get("model", ""),
                                       variant(r), r.get("profile", ""), r["num_envs"],
                                       r.get("seeds", 0)))


def series_label(record: dict, metric: str) -> str:
    """One line of the throughput plot.

    Training: device, env, model, seeds, network variant, profile; raw stepping: device, env,
    profile, batch mode (the network does not matter). A reset pool counts as one setting
    whatever its size (its size follows the batch).
    """
    pool = ", reset pool" if record.get("reset_pool") else ""
    if metric == "raw_env_steps_per_s":
        return (f"{record['device']}, {record['env']}, raw stepping, "
                f"{record.get('profile', '?')}, {record.get('batch_mode', '?')}{pool}")
    v = variant({k: x for k, x in record.items() if k != "reset_pool"})
    return (f"{record['device']}, {record['env']}, {record.get('model', '?')} "
            f"x{record.get('seeds', 1)} seeds{', ' + v if v else ''}, "
            f"{record.get('profile', '?')}{pool}")


def throughput_series(records: Sequence[dict]) -> dict[str, tuple[list[int], list[float]]]:
    """``label -> (num_envs, env steps/s)`` for the plot of throughput against batch size.

    One line per ``series_label``; raw stepping is taken from 1-seed records only, and each
    batch size once per line (the first record).
    """
    out: dict[str, dict[int, float]] = {}
    for r in records:
        for metric in ("train_env_steps_per_s", "raw_env_steps_per_s"):
            if r.get(metric) is None or (metric == "raw_env_steps_per_s" and r.get("seeds", 1) > 1):
                continue
            out.setdefault(series_label(r, metric), {}).setdefault(int(r["num_envs"]),
                                                                   float(r[metric]))
    return {k: (sorted(v), [v[n] for n in sorted(v)]) for k, v in out.items()}


RENDER_START = "<!-- bench-records:start (nervenet-jax bench --render; do not edit by hand) -->"
RENDER_END = "<!-- bench-records:end -->"


def render_doc(doc: str, records: Sequence[dict], plot: str | None = None) -> str:
    """``doc`` with the table of ``records`` (and a link to ``plot``) between the markers.

    The markers are appended at the end of ``doc`` the first time.
    """
    body = [RENDER_START, "", f"{len(records)} records.", "", render(records), ""]
    if plot:
        body += [f"![throughput against batch size]({plot})", ""]
    body.append(RENDER_END)
    block = "\n".join(body)
    if RENDER_START in doc and RENDER_END in doc:
        head, rest = doc.split(RENDER_START, 1)
        return head + block + rest.split(RENDER_END, 1)[1]
    return doc.rstrip("\n") + "\n\n## All records\n\n" + block + "\n"


def render(records: Sequence[dict]) -> str:
    """A markdown table of records (one row each)."""
    cols = ["device", "env", "model", "variant", "profile", "batch_mode", "num_envs", "seeds",
            "raw_env_steps_per_s",
            "train_env_steps_per_s", "train_over_raw", "wall_ratio_vs_one_seed", "compile_s",
            "peak_memory_bytes", "note"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in records:
        cells = []
        for c in cols:
            v = variant(r) if c == "variant" else r.get(c)
            if isinstance(v, float):
                v = f"{v:,.2f}" if v < 100 else f"{v:,.0f}"
            elif isinstance(v, int) and c == "peak_memory_bytes":
                v = f"{v / 2**30:.2f} GiB"
            cells.append("" if v is None else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render_folder(records_dir: str | Path, doc: str | Path,
                  plot: str | Path | None = "docs/bench_throughput.png") -> int:
    """Render the records of ``records_dir`` into ``doc`` (and ``plot``); returns their number."""
    from nervenet_jax import plotting

    records = bench_records(records_dir)
    if not records:
        raise ValueError(f"no throughput records in {records_dir}: run 'nervenet-jax bench' "
                         "(it writes them to --out) or pass the folder that holds them")
    doc = Path(doc)
    link = None
    if plot:
        plotting.plot_throughput(throughput_series(records), plot)
        link = os.path.relpath(plot, doc.parent)
    text = doc.read_text() if doc.exists() else "# Benchmarks\n"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(render_doc(text, records, link))
    return len(records)
