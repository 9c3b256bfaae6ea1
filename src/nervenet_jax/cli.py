"""The ``nervenet-jax`` command line: train, evaluate, robustness, transfer, plot, graph, envs,
bench, assets."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from nervenet_jax import driver, envs, sharding
from nervenet_jax.config import TrainConfig
from nervenet_jax.flags import (
    add_backend_flag,
    add_config_flags,
    changed_settings,
    given_settings,
    number,
)
from nervenet_jax.flags import (
    config_from_args as _config_over,
)
from nervenet_jax.transfer import FINETUNE_FIELDS


class UsageError(ValueError):
    """A bad argument, reported as one line with exit code 2."""


# -- defaults sized to the machine ------------------------------------------------------------
def default_config(backend: str) -> TrainConfig:
    """The embedded default run: NerveNet on CentipedeFour, sized to the backend."""
    if backend == "gpu":
        # The recipe of the shipped CentipedeFour agents (docs/results.md).
        return TrainConfig.from_flat(env="CentipedeFour", model="nervenet",
                                     total_steps=10_000_000, num_envs=1024, unroll_length=16,
                                     num_minibatches=8, update_epochs=4, profile="fast",
                                     prop_steps=2, checkpoint_every=25)
    return TrainConfig.from_flat(env="CentipedeFour", model="nervenet", total_steps=300_000,
                                 num_envs=16, unroll_length=64, num_minibatches=4,
                                 update_epochs=4, profile="fast", prop_steps=2,
                                 checkpoint_every=10)


def config_from_args(args: argparse.Namespace, backend: str,
                     base: TrainConfig | None = None) -> TrainConfig:
    """The config of the flags given, over ``base`` (default: the embedded one for backend).
    ``--xml PATH`` makes the body that file (its absolute path, its sha256 recorded)."""
    xml = getattr(args, "xml", None)
    if xml:
        if getattr(args, "env", None):
            raise UsageError("--xml names the body: leave out --env")
        path = str(Path(xml).resolve())
        envs.check_mjcf(path)
        args.env = path
        args.xml_sha256 = envs.file_sha256(path)
    return _config_over(args, base or default_config(backend))


# -- commands ----------------------------------------------------------------------------------
def _resume_plan(args: argparse.Namespace, backend: str) -> tuple[TrainConfig, dict, int]:
    """The config, checkpoints and target steps of ``train --resume RUN``.

    Without ``--total-steps`` the run goes on to the steps it was started for (its
    ``config.json``: a killed run finishes); with it, that many more steps per seed.
    """
    from nervenet_jax.driver import load_resume, resume_start

    run = Path(args.resume)
    wanted = list(args.seeds) if args.seeds else None
    resume = load_resume(run, wanted)
    old = next(iter(resume.values())).config
    cfg = config_from_args(args, backend, base=old).replace(seeds=tuple(resume))
    done = {s: int(ck.meta.get("env_steps") or 0) for s, ck in resume.items()}
    target = max(done.values()) + cfg.run.total_steps
    if args.total_steps is None:
        planned = run / "config.json"
        meta = json.loads(planned.read_text()) if planned.is_file() else {}
        target = int(meta.get("target_steps") or target)
        left = target - min(done.values())
        if left <= 0:
            raise ValueError(f"{run} already reached its {target} steps per seed; pass "
                             "--total-steps N to train N more")
        cfg = cfg.replace(total_steps=left)
    print(f"resuming {run}: env steps done per seed {done}, on to {target}", file=sys.stderr)
    changed = changed_settings(old, cfg)
    if changed:
        print("  settings changed from the checkpoint's: "
              + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in changed.items())
              + (" (the value function was trained under the old discount/reward scale)"
                 if {"gamma", "reward_scale"} & changed.keys() else ""), file=sys.stderr)
    for s, ck in resume.items():
        print(f"  seed {s}: {resume_start(cfg, ck)[1]}", file=sys.stderr)
    return cfg, resume, target


def cmd_train(args: argparse.Namespace) -> int:
    import jax

    from nervenet_jax.driver import run_training

    sharding.initialize(args.coordinator, args.num_processes, args.process_id)
    backend = jax.default_backend()
    resume, target = None, None
    if args.resume:
        cfg, resume, target = _resume_plan(args, backend)
    else:
        cfg = config_from_args(args, backend)
    seeds = list(cfg.run.seeds)
    if args.keep_snapshots and not cfg.run.checkpoint_every:
        raise ValueError("--keep-snapshots keeps the periodic checkpoints: pass "
                         "--checkpoint-every N as well")
    stamp = time.strftime('%Y%m%d-%H%M%S')
    bodies = cfg.env.names
    labels = [Path(b).stem if envs.is_mjcf_path(b) else b for b in bodies]
    out = Path(args.out or args.resume
               or f"runs/{'+'.join(labels)}-{cfg.network.model}-{stamp}")
    print(f"nervenet-jax train on {jax.devices()[0].device_kind} ({backend}), seeds {seeds}")
    print(json.dumps(cfg.to_dict(), indent=None))
    per = f"per body ({len(bodies)} bodies) and seed" if cfg.env.multi else "per seed"
    print(f"{cfg.num_iterations} iterations of {cfg.steps_per_iteration} env steps {per}; "
          f"writing {out}")
    bar = _progress(cfg.num_iterations * len(seeds), args.no_progress)
    latest: dict[int, float] = {}

    def on_row(seed: int, row: dict) -> None:
        if row.get("episode_return") is not None:
            latest[seed] = row["episode_return"]
        if bar is not None:
            ret = sum(latest.values()) / len(latest) if latest else float("nan")
            bar.set_postfix(ret=f"{ret:.1f}", steps_s=f"{row['steps_per_s']:.0f}")
            bar.update(1)
        elif row["iteration"] % max(1, cfg.num_iterations // 20) == 0:
            print(f"seed {seed} iter {row['iteration']} steps {int(row['env_steps'])} "
                  f"return {latest.get(seed, float('nan')):.1f} (latest episodes) "
                  f"steps/s {row['steps_per_s']:.0f}", file=sys.stderr, flush=True)

    calls = _iterations_per_call(args)
    cache = driver.use_compile_cache(args.compile_cache)

    def on_compiled(seconds: float) -> None:
        shape = (f"a start and a call of {min(calls, cfg.num_iterations)} iterations" if calls
                 else "the whole run as one program")
        print(f"compiled the training program ({shape}) in {seconds:.1f} s"
              + (f"; compile cache {cache}" if cache else ""), file=sys.stderr, flush=True)

    result = run_training(cfg, out, on_row, on_compiled, resume=resume,
                          keep_snapshots=args.keep_snapshots, iterations_per_call=calls,
                          target_steps=target)
    if bar is not None:
        bar.close()
    finals = {s: round(v["final_return"], 2) for s, v in result["seeds"].items()}
    total = cfg.num_iterations * cfg.steps_per_iteration * len(seeds) * len(bodies)
    print(f"done in {result['wall_s']:.1f} s ({total / result['wall_s']:.0f} env steps/s over "
          f"all seeds); final return by seed {finals}; best seed {result['best_seed']}")
    if jax.process_index() == 0:  # of several processes, the first writes the run
        print(f"checkpoints: {out}/seed*/checkpoint.npz, best: {out}/best/checkpoint.npz")
    return 0


def _iterations_per_call(args: argparse.Namespace) -> int:
    if args.iterations_per_call < 0:
        raise ValueError(f"--iterations-per-call must be >= 0 (0: the whole run as one "
                         f"program), got {args.iterations_per_call}")
    return args.iterations_per_call


def add_calls_flags(p: Any) -> None:
    """``--iterations-per-call`` and ``--compile-cache`` on parser or argument group ``p``, for
    the commands that train."""
    p.add_argument("--iterations-per-call", type=number, default=10, metavar="N",
                   help="run training as calls of N iterations that return their metrics (the "
                   "compile cache can keep them; metrics and periodic checkpoints are written "
                   "after each call); 0: the whole run as one program that reports every "
                   "iteration by host callbacks, which no cache keeps (default 10)")
    p.add_argument("--compile-cache", default=driver.default_compile_cache(), metavar="DIR",
                   help="JAX's persistent compilation cache: a second run of the same settings "
                   "loads its programs instead of compiling them ('none': JAX's own setting; "
                   "default $NERVENET_JAX_COMPILE_CACHE or ~/.cache/nervenet-jax/xla)")


def _progress(total: int, disabled: bool):
    if disabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="it", dynamic_ncols=True)


def cmd_plot(args: argparse.Namespace) -> int:
    from nervenet_jax.plotting import plot_finetune, plot_runs

    tables = [r for r in args.runs if Path(r).suffix == ".json"
              or (Path(r) / "transfer.json").is_file()]
    runs = [r for r in args.runs if r not in tables]
    if tables and runs and args.metric != "episode_return":
        raise UsageError("transfer tables hold episode returns only: leave out --metric, or "
                         "plot the run folders alone")
    # with any transfer table: fine-tuning curves, run folders drawn beside them
    out = plot_finetune(tables, args.out, runs) if tables else plot_runs(runs, args.out,
                                                                          args.metric)
    print(f"wrote {out}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from nervenet_jax import bench

    if args.render:
        return _render_bench(args)
    def progress(what: str, result: dict) -> None:
        print(f"bench {what}: {json.dumps(result)}", file=sys.stderr, flush=True)

    records = bench.run(bench.BenchPlan.from_args(args), out_dir=args.out, progress=progress)
    for r in records:
        print(json.dumps(r))
    return 0


def _render_bench(args: argparse.Namespace) -> int:
    """``bench --render RECORDS``: the records' table into ``--doc``, their plot to ``--plot``."""
    from nervenet_jax import records

    n = records.render_folder(args.render, args.doc, args.plot or None)
    print(f"rendered {n} records into {args.doc}" + (f" and {args.plot}" if args.plot else ""))
    return 0


def _seeds_arg(text: str | None) -> str | list[int] | None:
    """``--seeds``: None, 'all', or a list of distinct seed numbers."""
    if text in (None, "all"):
        return text
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise UsageError(f"--seeds takes 'all' or comma-separated integers, got {text!r}"
                         ) from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise UsageError(f"--seeds needs distinct integers, got {text!r}")
    return seeds


def cmd_transfer(args: argparse.Namespace) -> int:
    from nervenet_jax import transfer

    targets = [t for t in args.to.split(",") if t]
    overrides = given_settings(args, "ft_")
    calls = _iterations_per_call(args)
    if args.finetune_steps > 0:
        driver.use_compile_cache(args.compile_cache)
    table = transfer.run(args.source, targets, models=args.models, episodes=args.episodes,
                         finetune_steps=args.finetune_steps, out=args.out, seed=args.seed,
                         profile=args.profile, max_steps=args.max_steps, backend=args.backend,
                         finetune_overrides=overrides, scratch=args.scratch,
                         seeds=_seeds_arg(args.seeds),
                         log=lambda line: print(f"[transfer] {line}", file=sys.stderr,
                                                flush=True), iterations_per_call=calls,
                         xml=args.xml)
    print(json.dumps(table, indent=1))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="nervenet-jax", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train with PPO (no flags: the embedded default)")
    t.add_argument("--out", help="run directory (default runs/ENV-MODEL-TIME)")
    t.add_argument("--resume", metavar="RUN_DIR", help="continue the seeds of this run from their "
                   "latest checkpoints, in place unless --out is given: on to the steps it was "
                   "started for, or --total-steps more (its config unless flags override)")
    t.add_argument("--keep-snapshots", action="store_true", help="keep every periodic "
                   "checkpoint as seed<k>/snapshots/step<env steps>/, not only the latest "
                   "(needs --checkpoint-every)")
    t.add_argument("--no-progress", action="store_true", help="print lines, no progress bar")
    t.add_argument("--xml", metavar="PATH", help="train on this MJCF file (the generic "
                   "locomotion task; --task sets its options) instead of --env")
    add_calls_flags(t)
    sharding.add_distributed_flags(t.add_argument_group("several processes (hosts)"))
    add_config_flags(t)
    t.set_defaults(fn=cmd_train)

    from nervenet_jax import describe, evaluate, render, robustness

    evaluate.add_command(sub)
    render.add_command(sub)
    robustness.add_command(sub)

    tr = sub.add_parser("transfer", help="zero-shot (and fine-tuned) transfer of a checkpoint")
    tr.add_argument("--from", dest="source", required=True, help="checkpoint or run directory")
    tr.add_argument("--to", required=True, help="comma-separated target environments or MJCF "
                    "files (NerveNet / TreeNet, node kinds the checkpoint knows)")
    tr.add_argument("--xml", metavar="PATH", help="the MJCF file of a checkpoint trained with "
                    "--xml, where it now lies (it must be the same file)")
    tr.add_argument("--models", default=None, help="transfer schemes: for MLP checkpoints "
                    "mlpaa,mlpp (default both); ignored for NerveNet/TreeNet")
    tr.add_argument("--episodes", type=number, default=100)
    tr.add_argument("--finetune-steps", type=number, default=0)
    tr.add_argument("--profile", choices=["faithful", "fast"], default="faithful")
    tr.add_argument("--max-steps", type=number, default=1000)
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--seeds", default=None, help="pre-trained seeds of the run directory to "
                    "transfer: 'all' or comma-separated seed numbers (default: its best "
                    "checkpoint); zero-shot numbers are averaged over them and they are "
                    "fine-tuned together (vmapped)")
    add_backend_flag(tr)
    tr.add_argument("--out", help="directory for the table (transfer.json) and fine-tune runs")
    ft = tr.add_argument_group("fine-tuning (default: the checkpoint's own training settings)")
    add_calls_flags(ft)
    ft.add_argument("--scratch", action="store_true", help="also train from scratch with the "
                    "same settings (the baseline curve)")
    add_config_flags(tr, FINETUNE_FIELDS, prefix="finetune-", dest_prefix="ft_")
    tr.set_defaults(fn=cmd_transfer)

    pl = sub.add_parser("plot", help="learning curves of runs (mean and spread over seeds), or "
                        "fine-tuning curves of 'transfer --out' folders")
    pl.add_argument("runs", nargs="+", help="run folders, or transfer.json files / folders")
    pl.add_argument("--out", default="curve.png")
    pl.add_argument("--metric", default="episode_return")
    pl.set_defaults(fn=cmd_plot)

    describe.add_commands(sub)

    b = sub.add_parser("bench", help="benchmark env stepping and training; writes records")
    from nervenet_jax.bench import add_bench_flags

    add_bench_flags(b)
    b.set_defaults(fn=cmd_bench)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.fn(args) or 0)
    except (ValueError, FileNotFoundError) as err:
        print(f"nervenet-jax {args.command}: error: {' '.join(str(err).split())}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"nervenet-jax {args.command}: interrupted", file=sys.stderr)
        return 130


def _run() -> Any:
    sys.exit(main())


if __name__ == "__main__":
    _run()
