"""Host-side driver of training runs: seeds by vmap, metrics files, checkpoints, timing."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from nervenet_jax import checkpoint
from nervenet_jax.train import (
    Hyper,
    Init,
    OptimizerState,
    TrainConfig,
    TrainState,
    compile_in_calls,
    make_setup,
    make_train,
    over_runs,
    runs_batching,
    stack_inits,
)


class MetricsWriter:
    """Appends one JSON line per iteration to ``seed<k>/metrics.jsonl`` and tracks steps/s."""

    def __init__(self, out: Path | None, seeds: Sequence[int], steps_per_iteration: int,
                 on_row: Callable[[int, dict], None] | None = None,
                 step_offsets: dict[int, int] | None = None, parallel: bool = True) -> None:
        self.out, self.seeds, self.spi, self.on_row = out, list(seeds), steps_per_iteration, on_row
        self.parallel = parallel  # seeds vmapped together (else one after another, lax.map)
        self.offsets = dict(step_offsets or {})  # env steps done before this run (resumed seeds)
        self.start = time.perf_counter()
        self.last: dict[int, float] = {}
        self.rows: dict[int, list[dict]] = {s: [] for s in self.seeds}
        self.files = {}
        if out is not None:
            for s in self.seeds:
                d = out / f"seed{s}"
                d.mkdir(parents=True, exist_ok=True)
                self.files[s] = open(d / "metrics.jsonl", "w")

    def __call__(self, run: int, iteration: int, metrics: dict[str, float],
                 seconds: float | None = None) -> None:
        """One iteration's row; ``seconds`` is its duration when known (rows that reach the
        host together, from a call of several iterations), else the time since the last row."""
        now = time.perf_counter()
        seed = self.seeds[run] if run < len(self.seeds) else run
        # Under vmap every seed reports each iteration: count the batch's steps once per round.
        # Under lax.map the seeds run one after another: time since the last report of any.
        clock = run if self.parallel else -1
        prev = self.last.get(clock, self.start)
        self.last[clock] = now
        dt = max(now - prev if seconds is None else seconds, 1e-9)
        together = self.parallel and len(self.seeds) > 1
        if self.offsets.get(seed) and "env_steps" in metrics:
            metrics = dict(metrics, env_steps=metrics["env_steps"] + self.offsets[seed])
        row = dict(metrics, seed=seed, iteration=iteration, wall_s=now - self.start,
                   steps_per_s=self.spi * len(self.seeds) / dt if together else self.spi / dt)
        row = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}
        self.rows.setdefault(seed, []).append(row)
        if seed in self.files:
            self.files[seed].write(json.dumps(row) + "\n")
            self.files[seed].flush()
        if self.on_row is not None:
            self.on_row(seed, row)

    def close(self) -> None:
        for f in self.files.values():
            f.close()


def recent_return(rows: Sequence[dict], fraction: float = 0.1) -> float:
    """Mean episode return over the last ``fraction`` of the iterations that finished episodes."""
    finite = [r["episode_return"] for r in rows if r.get("episode_return") is not None]
    if not finite:
        return math.nan
    tail = finite[-max(1, int(len(finite) * fraction)):]
    return float(np.mean(tail))


def finalize(out: str | Path) -> int | None:
    """Pick the best seed of a run stopped early (from its periodic checkpoints) into ``best/``.

    Returns the best seed, or ``None`` when the run left no checkpoint.
    """
    out = Path(out)
    scored = []
    for path in sorted(out.glob(f"seed*/{checkpoint.FILENAME}")):
        ck = checkpoint.load(path)
        score = ck.meta.get("final_return")
        scored.append((-math.inf if score is None or math.isnan(score) else score, ck))
    if not scored:
        return None
    _, ck = max(scored, key=lambda x: x[0])
    checkpoint.save(out / "best", ck.config, ck.params, ck.obs_stats, optimizer=ck.optimizer,
                    **{k: v for k, v in ck.meta.items() if k not in ("format", "config")})
    return ck.meta.get("seed")


def load_resume(path: str | Path, seeds: Sequence[int] | None = None
                ) -> dict[int, checkpoint.Checkpoint]:
    """The per-seed checkpoints of a run directory, to continue training from.

    ``seeds=None`` takes every ``seed<k>/`` of the run. Raises ``ValueError`` naming what is
    missing.
    """
    if not checkpoint.seed_files(path):
        raise ValueError(f"{path} holds no seed<k>/{checkpoint.FILENAME}: resume takes a run "
                         "directory written by 'nervenet-jax train'")
    return checkpoint.load_seeds(path, seeds)


def resume_start(config: TrainConfig, ck: checkpoint.Checkpoint) -> tuple[Init, str]:
    """Where a seed resumed from ``ck`` under ``config`` starts, and a line saying what of the
    optimiser carries over.

    Adam's moments and step count carry over whenever the checkpoint holds them. The adapted
    learning rate carries over unless ``config`` changes the learning rate or its schedule
    (a new one then starts from ``config.learning_rate``), and so does the KL coefficient
    unless the KL settings change. Checkpoints written before optimiser states were kept
    start the optimiser afresh.
    """
    old, opt = ck.config, ck.optimizer
    if opt is None:
        return Init(ck.params, ck.obs_stats), ("the checkpoint holds no optimiser state "
                                               "(written by an older version): the optimiser "
                                               "starts afresh")
    keep_lr = (config.lr_schedule == old.lr_schedule == "adaptive"
               and config.learning_rate == old.learning_rate)
    keep_kl = (config.adaptive_kl_coef == old.adaptive_kl_coef
               and (config.kl_target, config.kl_coef) == (old.kl_target, old.kl_coef))
    lr = opt.lr if keep_lr else jnp.float32(config.learning_rate)
    kl_coef = opt.kl_coef if keep_kl else jnp.float32(config.kl_coef)
    note = ("optimiser state restored: Adam's moments, "
            + (f"the adapted learning rate {float(lr):.3g}" if keep_lr
               else f"learning rate restarted at {float(lr):.3g} (its settings changed)")
            + ", " + (f"KL coefficient {float(kl_coef):.3g}" if keep_kl
                      else f"KL coefficient restarted at {float(kl_coef):.3g}"))
    return Init(ck.params, ck.obs_stats, OptimizerState(opt.opt_state, lr, kl_coef)), note


def _check_resumable(config: TrainConfig, setup: Any, resume: dict) -> None:
    template = jax.tree_util.tree_map(np.shape, setup.network.init(jax.random.PRNGKey(0)))
    for seed, ck in resume.items():
        if ck.config.env != config.env or ck.config.model != config.model:
            raise ValueError(
                f"seed {seed}: the checkpoint is {ck.config.model} on {ck.config.env}, the run "
                f"is {config.model} on {config.env}; to move a policy to another agent use "
                "'nervenet-jax transfer'")
        if jax.tree_util.tree_map(np.shape, ck.params) != template:
            raise ValueError(f"seed {seed}: the checkpoint's network does not match this "
                             "config's (hidden sizes, propagation steps ...); resume with the "
                             "checkpoint's own network settings")


def run_training(config: TrainConfig, seeds: Sequence[int] = (0,), out: str | Path | None = None,
                 on_row: Callable[[int, dict], None] | None = None,
                 on_compiled: Callable[[float], None] | None = None,
                 resume: dict[int, checkpoint.Checkpoint] | None = None,
                 keep_snapshots: bool = False, iterations_per_call: int = 0) -> dict[str, Any]:
    """Train ``config`` for every seed in one program (vmapped; on CPU one after another, see
    ``train.runs_batching``), write metrics and checkpoints to ``out``.

    ``resume`` (seed -> checkpoint, see ``load_resume``) continues those seeds from their
    parameters, observation normaliser and optimiser state (see ``resume_start``) for
    ``config.total_steps`` more steps; reported env steps count on from the checkpoint's.
    Returns the compile time, the wall time and, per seed, the final metrics. With
    ``keep_snapshots`` every periodic checkpoint is also kept as
    ``seed<k>/snapshots/step<env steps>/`` (for studying how transfer changes along training),
    not only overwritten.

    ``iterations_per_call`` 0 compiles the whole run as one program that reports by host
    callbacks (``make_train``); N > 0 compiles a start and a call of N iterations
    (``make_chunked``) that return their metrics, so JAX's persistent compilation cache can keep
    them (a second run of the same config skips most of the compile). Metrics then reach the
    files N iterations at a time, and a periodic checkpoint is saved at the end of the call in
    which its iteration falls.
    """
    config.validate()
    seeds = list(seeds)
    if resume is not None and sorted(resume) != sorted(seeds):
        raise ValueError(f"resume has checkpoints for seeds {sorted(resume)}, the run trains "
                         f"seeds {sorted(seeds)}")
    offsets = {s: int(resume[s].meta.get("env_steps") or 0) for s in seeds} if resume else {}
    out_dir = Path(out) if out is not None else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "config.json").write_text(json.dumps(
            {"config": config.to_dict(), "seeds": seeds}, indent=2))
    setup = make_setup(config)
    if resume is not None:
        _check_resumable(config, setup, resume)
    batching = runs_batching()
    writer = MetricsWriter(out_dir, seeds, config.steps_per_iteration, on_row, offsets,
                           parallel=batching == "vmap")
    graph = setup.graph.to_dict()
    extra = {"resumed_from_steps": offsets} if resume else {}
    device = jax.devices()[0].device_kind

    def steps_done(seed: int, iterations: int) -> int:
        """Env steps of ``seed`` after ``iterations`` of this run, counting a resumed start."""
        return offsets.get(seed, 0) + iterations * config.steps_per_iteration

    def snapshot(run: int, iteration: int, params: Any, stats: Any,
                 optimizer: OptimizerState) -> None:
        """A periodic checkpoint of one seed, so a run stopped early still leaves its policy."""
        if out_dir is None:
            return
        seed = seeds[run]
        steps = steps_done(seed, iteration)
        folders = [out_dir / f"seed{seed}"]
        if keep_snapshots:
            folders.append(out_dir / f"seed{seed}" / "snapshots" / f"step{steps:010d}")
        for folder in folders:
            checkpoint.save(folder, config, params, stats, graph=graph, optimizer=optimizer,
                            seed=seed, final_return=recent_return(writer.rows.get(seed, [])),
                            env_steps=steps, partial=True, device=device, **extra)

    # A resumed seed gets a fresh key stream (its start key folded with the steps already done).
    keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(s), offsets[s]) if resume
                      else jax.random.PRNGKey(s) for s in seeds])
    args: tuple = (keys, Hyper.per_run(config, len(seeds)))
    if resume is not None:
        args += (stack_inits([resume_start(config, resume[s])[0] for s in seeds]),)
    t0 = time.perf_counter()
    if iterations_per_call:
        go = compile_in_calls(config, iterations_per_call, args, writer, snapshot, setup,
                              batching)
    else:
        compiled = jax.jit(over_runs(make_train(config, writer, setup, on_params=snapshot),
                                     batching)).lower(*args).compile()

        def go() -> TrainState:
            return compiled(*args)[0]
    compile_s = time.perf_counter() - t0
    if on_compiled is not None:
        on_compiled(compile_s)
    writer.start = time.perf_counter()
    try:
        state = go()
        jax.block_until_ready(state.params)
    finally:
        writer.close()
    wall_s = time.perf_counter() - writer.start
    finals = {}
    for k, s in enumerate(seeds):
        params = jax.tree_util.tree_map(lambda x, k=k: x[k], state.params)
        stats = jax.tree_util.tree_map(lambda x, k=k: x[k], state.obs_stats)
        optimizer = jax.tree_util.tree_map(
            lambda x, k=k: x[k], OptimizerState(state.opt_state, state.lr, state.kl_coef))
        final = recent_return(writer.rows.get(s, []))
        finals[s] = {"final_return": final, "params": params, "obs_stats": stats,
                     "optimizer": optimizer}
        if out_dir is not None:
            checkpoint.save(out_dir / f"seed{s}", config, params, stats, graph=graph,
                            optimizer=optimizer, seed=s, final_return=final,
                            env_steps=steps_done(s, config.num_iterations), device=device,
                            **extra)
    best = max(seeds, key=lambda s: -math.inf if math.isnan(finals[s]["final_return"])
               else finals[s]["final_return"])
    if out_dir is not None:
        checkpoint.save(out_dir / "best", config, finals[best]["params"],
                        finals[best]["obs_stats"], graph=graph,
                        optimizer=finals[best]["optimizer"], seed=best,
                        final_return=finals[best]["final_return"],
                        env_steps=steps_done(best, config.num_iterations), **extra)
        summary = {"compile_s": compile_s, "wall_s": wall_s, "best_seed": best,
                   "iterations_per_call": iterations_per_call,
                   "env_steps_per_seed": config.num_iterations * config.steps_per_iteration,
                   "device": device, **extra,
                   "final_return": {str(s): finals[s]["final_return"] for s in seeds}}
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return {"compile_s": compile_s, "wall_s": wall_s, "best_seed": best, "seeds": finals,
            "rows": writer.rows}
