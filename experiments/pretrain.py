"""Pre-training on one GPU: several training programs, each in its own process, under a deadline.

Usage (on the GPU machine):
    python experiments/pretrain.py --plan centipede-a --out $OUT --deadline-s 560 --parallel 2

Each job (env, model, config, seeds) runs ``driver.run_training`` in a child process, so one
job's XLA compile (CPU-bound) overlaps another's training on the GPU. Jobs start in plan order,
``--parallel`` at a time; at the deadline unfinished jobs are stopped. Finished runs (metrics,
one checkpoint per seed and the best one; snapshots without the optimiser state) are packed into
``runs-<job>.tar.gz`` (more than two seeds: ``runs-<job>-part<k>.tar.gz``, two seeds each), each
below the device's 16 MiB per file; one record per job (device, throughput, compile time, peak
GPU memory) goes to ``records.json``. Rewards under
``faithful`` physics are measured afterwards (``experiments/zero_shot.py``), not here.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tarfile
import time
from pathlib import Path

COMMON = dict(num_envs=1024, unroll_length=16, num_minibatches=8, update_epochs=4,
              prop_steps=2, profile="fast", checkpoint_every=25)
SNAKE = dict(COMMON, gamma=0.999)
# 2,048 env steps per update, as the original's batch (256 envs x 8), every 250 updates kept
SMALL = dict(num_envs=256, unroll_length=8, num_minibatches=8, update_epochs=4,
             checkpoint_every=250)
SNAKE_SMALL = dict(SNAKE, **dict(SMALL, num_envs=128, unroll_length=16))
# the recipe of the CPU-trained NerveNet Snakes (checkpoints/README.md): 32 envs x 64, gamma 0.99
SNAKE_CPU = dict(COMMON, num_envs=32, unroll_length=64, num_minibatches=4, checkpoint_every=100)

# directed Snakes at 128 envs x 64 (8,192 steps per update), the shape of the later stages
SNAKE_128x64 = dict(num_envs=128, unroll_length=64, num_minibatches=4, edge_direction="directed")
# the `faithful` stage of the shipped SnakeThree agents (checkpoints/README.md): gae_lambda 1.0
# (a `faithful` resume with 0.95 lowers its own return), a small linearly decaying rate
SNAKE_FAITHFUL_FINISH = dict(SNAKE_128x64, profile="faithful", gae_lambda=1.0,
                             learning_rate=3e-5, lr_schedule="linear", value_warmup=15,
                             checkpoint_every=30)


def job(env: str, model: str, steps: float, seeds=(0, 1, 2), tag: str = "",
        snapshots: bool = False, resume_tag: str | None = None, **kw) -> dict:
    """A plan's job; ``resume_tag`` names the job whose runs ``--resume`` continues (default:
    this one), so a job can go on from another's checkpoints under new settings."""
    cfg = dict(COMMON, env=env, model=model, total_steps=int(steps))
    cfg.update(kw)
    spec = {"name": f"{model}-{env}{tag}", "config": cfg, "seeds": list(seeds),
            "snapshots": snapshots}
    if resume_tag is not None:
        spec["resume_name"] = f"{model}-{env}{resume_tag}"
    return spec


# directed edge types (separate message functions down and up the tree), which
# lifted every Snake zero-shot row above the paper; the same question for CentipedeSix and
# CentipedeFour (one torso between two others appears only beyond four)
DIRECTED = [job(e, "nervenet", steps, tag="-small-directed", snapshots=True,
                **dict(SMALL, reset_pool=256, message_passing="dense", matmul_precision="bf16x3",
                       edge_direction="directed"))
            for e, steps in (("CentipedeSix", 5e6), ("CentipedeFour", 5e6))]


def directed_32x64(env: str) -> dict:
    """The first stage of the shipped SnakeThree agents' recipe: directed NerveNet by the CPU
    recipe (32 envs x 64, `fast`), 8 vmapped seeds to 6.0M steps each."""
    return job(env, "nervenet", 6e6, seeds=tuple(range(8)), tag="-32x64-directed",
               snapshots=True, **dict(SNAKE_CPU, edge_direction="directed"))


def directed_32x64_faithful_a(env: str) -> dict:
    """Its second stage: the first stage's runs on under `faithful` physics to 8.5M steps."""
    return job(env, "nervenet", 8.5e6, seeds=tuple(range(8)), tag="-32x64-directed-faithful-a",
               resume_tag="-32x64-directed", snapshots=True, **SNAKE_FAITHFUL_FINISH)


PLANS = {
    "tiny": [job("SnakeThree", "nervenet", 4096, seeds=(0, 1), num_envs=8, unroll_length=16,
                 max_episode_steps=20, checkpoint_every=4),
             job("CentipedeFour", "mlp", 4096, seeds=(0,), num_envs=8, unroll_length=16,
                 max_episode_steps=20)],
    "centipede-a": [job("CentipedeSix", "nervenet", 10e6), job("CentipedeFour", "nervenet", 10e6),
                    job("CentipedeFour", "mlp", 10e6)],
    "centipede-six": [job("CentipedeSix", m, 8e6) for m in ("nervenet", "mlp", "treenet")],
    "centipede-nervenet": [job("CentipedeSix", "nervenet", 8e6),
                           job("CentipedeFour", "nervenet", 7e6)],
    "centipede-baselines": [job(e, m, 5e6) for m in ("mlp", "treenet")
                            for e in ("CentipedeSix", "CentipedeFour")],
    "centipede-rest": [job("CentipedeSix", "nervenet", 8e6)]
    + [job(e, m, 5e6) for m in ("mlp", "treenet") for e in ("CentipedeSix", "CentipedeFour")],
    "six-nervenet": [job("CentipedeSix", "nervenet", 8e6)],
    # 2,048 steps per update (the original's batch size), every periodic checkpoint kept, beside
    # a SnakeThree run under faithful physics (for the faithful -> fast fidelity direction)
    "six-small": [job("CentipedeSix", "nervenet", 12e6, tag="-small", snapshots=True, **SMALL),
                  job("SnakeThree", "nervenet", 15e6, tag="-faithful",
                      **dict(SNAKE, profile="faithful"))],
    # the CentipedeSix run above continued (--resume), and the Snakes at 2,048 steps
    # per update (128 envs x 16: a longer unroll for gamma 0.999 than the Centipede's 8)
    "small-batch": [job("CentipedeSix", "nervenet", 12e6, tag="-small", snapshots=True, **SMALL)]
    + [job(e, "nervenet", 20e6, tag="-small", snapshots=True, **SNAKE_SMALL)
       for e in ("SnakeThree", "SnakeFour")],
    # the CentipedeSix run above continued with a pool of start states (a shorter
    # compile), and the CPU-trained NerveNet Snakes continued on their own recipe
    "six-small-pool": [job("CentipedeSix", "nervenet", 12e6, tag="-small", snapshots=True,
                     **dict(SMALL, reset_pool=4096)),
                 job("SnakeThree", "nervenet", 12e6, tag="-cpu-recipe", **SNAKE_CPU),
                 job("SnakeFour", "nervenet", 7e6, tag="-cpu-recipe", **SNAKE_CPU)],
    # the 2,048-step variant (shipped at 1.536M steps) continued to 6M per seed,
    # every 250 updates kept, with the measured-faster network settings of the bench
    "six-small-6m": [job("CentipedeSix", "nervenet", 6e6, tag="-small", snapshots=True,
                         **dict(SMALL, reset_pool=256, message_passing="dense",
                                matmul_precision="bf16x3"))],
    # the same recipe from scratch on five more seeds (3-7), vmapped, to pick
    # checkpoints on the own body from more runs than three
    "six-small-seeds3to7": [job("CentipedeSix", "nervenet", 5e6, seeds=(3, 4, 5, 6, 7),
                                tag="-small-seeds3to7", snapshots=True,
                                **dict(SMALL, reset_pool=256, message_passing="dense",
                                       matmul_precision="bf16x3"))],
    "centipede-directed": DIRECTED,
    "six-directed": DIRECTED[:1],  # the CentipedeSix job alone, the card to itself
    # the same with the normaliser's statistics pooled per kind (obs_norm="kind"),
    # so a longer body's new and re-placed nodes meet the statistics their weights trained on
    "six-directed-kind": [job("CentipedeSix", "nervenet", 5e6, tag="-small-directed-kind",
                              snapshots=True, obs_norm="kind",
                              **dict(SMALL, reset_pool=256, message_passing="dense",
                                     matmul_precision="bf16x3", edge_direction="directed"))],
    # directed in the legs only (hips and ankles send up the tree with functions of
    # their own, the spine undirected), 9 of 11 zero-shot rows at 1.5M on two CPU seeds; eight
    # vmapped seeds to 3.0M, to read its CpCentipedeEight mean against the seed spread
    "six-legs-kind": [job("CentipedeSix", "nervenet", 3e6, seeds=tuple(range(8)),
                          tag="-small-legs-kind", snapshots=True, obs_norm="kind",
                          directed_kinds=("lefthip", "righthip", "ankle"),
                          **dict(SMALL, reset_pool=256, message_passing="dense",
                                 matmul_precision="bf16x3", edge_direction="directed"))],
    # the directed NerveNet Snakes on a GPU from scratch, 8 vmapped seeds each (to
    # pick 3 on the own body). 2,048 steps per update and gamma 0.99 as the CPU recipe, but
    # 128 envs x 16 instead of 32 x 64, so the card steps 4 times the envs per step
    "snake-directed": [job(e, "nervenet", 40e6, seeds=tuple(range(8)), tag="-128x16-directed",
                           snapshots=True, num_envs=128, unroll_length=16, num_minibatches=4,
                           checkpoint_every=200, edge_direction="directed")
                       for e in ("SnakeThree", "SnakeFour")],
    # ... which learns 4-5 times slower per sample than 32 x 64 (training return 265-295 at 6.9M
    # against 325 at 6M): those runs continued with the CPU recipe's unroll of 64 (8,192 steps
    # per update, as 128-env resumes)
    "snake-directed-64": [job(e, "nervenet", 40e6, seeds=tuple(range(8)),
                              tag="-128x64-directed-resumed", resume_tag="-128x16-directed",
                              snapshots=True, **dict(SNAKE_128x64, checkpoint_every=50))
                          for e in ("SnakeThree", "SnakeFour")],
    # the CPU recipe itself (32 envs x 64, the shipped directed Snakes' first 6.0M steps) with 8
    # vmapped seeds: on one H100 the 6.0M fit one call (466 s); --resume goes on
    "snake-directed-32x64": [directed_32x64("SnakeThree")],
    # then the shipped SnakeThree agents' later stages (checkpoints/README.md): under `fast`
    # physics at 128 envs x 64 and a rate of 1e-4 to 12M per seed, then under `faithful` physics
    # with gae_lambda 1.0, a rate of 3e-5 decayed linearly over what is left and a value warm-up
    "snake-directed-32x64-b": [job("SnakeThree", "nervenet", 12e6, seeds=tuple(range(8)),
                                   tag="-32x64-directed-b", resume_tag="-32x64-directed",
                                   snapshots=True,
                                   **dict(SNAKE_128x64, learning_rate=1e-4, checkpoint_every=60))],
    "snake-directed-32x64-faithful": [job("SnakeThree", "nervenet", 14.5e6, seeds=tuple(range(8)),
                                          tag="-32x64-directed-faithful",
                                          resume_tag="-32x64-directed-b", snapshots=True,
                                          **SNAKE_FAITHFUL_FINISH)],
    # the `faithful` stage straight after the first (6.0M -> 8.5M), one call cheaper: on the CPU
    # 1M such steps from the 6.0M-step directed set moved it from 345.3 to 346.3
    "snake-directed-32x64-faithful-a": [directed_32x64_faithful_a("SnakeThree")],
    # the same two stages for SnakeFour (the shipped NerveNet SnakeFour agents)
    "snake-directed-four-32x64": [directed_32x64("SnakeFour")],
    "snake-directed-four-32x64-faithful-a": [directed_32x64_faithful_a("SnakeFour")],
    # the Snake baselines on a GPU by the recipe of the shipped CPU-trained ones (32 envs x 64,
    # undirected), 3.0M steps each (on the CPU TreeNet was stopped at 0.6-1.0M for time)
    "snake-baselines-32x64": [job(e, m, 3e6, tag="-32x64", snapshots=False,
                                  **dict(SNAKE_CPU, checkpoint_every=50))
                              for m in ("mlp", "treenet") for e in ("SnakeThree", "SnakeFour")],
    # MLP-Bind (appendix D) on the Centipedes by the MLP Centipedes' recipe, MJX's JAX step
    "centipede-mlp-bind": [job(e, "mlp-bind", 5e6, physics_impl="jax")
                           for e in ("CentipedeSix", "CentipedeFour")],
    "six-nervenet-mlp": [job("CentipedeSix", "nervenet", 8e6), job("CentipedeSix", "mlp", 6e6)],
    "centipede-four": [job("CentipedeFour", "nervenet", 8e6), job("CentipedeFour", "mlp", 8e6),
                       job("SnakeFour", "nervenet", 15e6, **SNAKE),
                       job("SnakeThree", "mlp", 15e6, **SNAKE)],
    "centipede-b": [job("CentipedeSix", "mlp", 10e6), job("CentipedeSix", "treenet", 10e6),
                    job("CentipedeFour", "treenet", 10e6)],
    "snake": [job("SnakeThree", "nervenet", 20e6, **SNAKE), job("SnakeFour", "nervenet", 20e6,
                                                                 **SNAKE),
              job("SnakeThree", "mlp", 20e6, **SNAKE), job("SnakeFour", "mlp", 20e6, **SNAKE),
              job("SnakeThree", "treenet", 20e6, **SNAKE),
              job("SnakeFour", "treenet", 20e6, **SNAKE)],
}


def with_resume(spec: dict, folder: str | None) -> dict | None:
    """The job continued from ``folder/runs/<name>`` when every seed has a checkpoint there,
    else from the runs of ``resume_name`` (another job's, under other settings), else from the
    start; None when it has already trained its steps."""
    from nervenet_jax.checkpoint import FILENAME, read_meta  # jax imported, no GPU touched

    if not folder:
        return spec
    for name in dict.fromkeys((spec["name"], spec.get("resume_name", spec["name"]))):
        run = Path(folder) / "runs" / name
        files = [run / f"seed{seed}" / FILENAME for seed in spec["seeds"]]
        if all(f.is_file() for f in files):
            break
    else:
        return spec  # nothing to continue (or a seed never checkpointed): run it from the start
    done = [int(read_meta(f).get("env_steps") or 0) for f in files]
    cfg = spec["config"]
    left = cfg["total_steps"] - min(done)
    if left < cfg["num_envs"] * cfg["unroll_length"]:
        print(f"{spec['name']}: already trained {min(done)} steps per seed, skipped", flush=True)
        return None
    return dict(spec, config=dict(cfg, total_steps=left), resume=str(run))


def run_job(spec: dict, out: Path) -> None:
    """Child process: one training run, its record written next to its run folder."""
    import jax

    from nervenet_jax import bench
    from nervenet_jax.config import TrainConfig
    from nervenet_jax.driver import load_resume, run_training

    # caches the small programs only: JAX stores no program with host callbacks, and training
    # as one program reports its metrics by one
    jax.config.update("jax_compilation_cache_dir", "/tmp/jax-cache")
    cfg = TrainConfig.from_dict(spec["config"]).replace(seeds=tuple(spec["seeds"]))
    run_dir = out / "runs" / spec["name"]
    resume = load_resume(spec["resume"], spec["seeds"]) if spec.get("resume") else None
    rec = {"run": spec["name"], "device": bench.device_name(), "env": cfg.env.name,
           "model": cfg.network.model, "profile": cfg.env.profile, "num_envs": cfg.run.num_envs,
           "seeds": len(spec["seeds"]), "config": cfg.to_dict(),
           "resumed_from": spec.get("resume"),
           "concurrent_jobs": int(os.environ.get("PRETRAIN_PARALLEL", "1"))}
    (out / "records").mkdir(parents=True, exist_ok=True)

    def compiled(seconds: float) -> None:
        print(f"{spec['name']} compiled in {seconds:.1f} s", flush=True)
        # what a job stopped at the deadline leaves: pack() completes it from the metrics
        (out / "records" / f"{spec['name']}.partial.json").write_text(
            json.dumps(dict(rec, compile_s=seconds), indent=1))

    res = run_training(cfg, run_dir, resume=resume, keep_snapshots=spec.get("snapshots", False),
                       on_compiled=compiled, iterations_per_call=0)
    steps = cfg.num_iterations * cfg.steps_per_iteration * len(spec["seeds"])
    rec.update({"env_steps": steps, "compile_s": res["compile_s"], "wall_s": res["wall_s"],
                "train_env_steps_per_s": steps / res["wall_s"],
                "peak_memory_bytes": bench.peak_memory(), "best_seed": res["best_seed"],
                "final_return": {str(s): v["final_return"] for s, v in res["seeds"].items()}})
    (out / "records" / f"{spec['name']}.json").write_text(json.dumps(rec, indent=1))
    (out / "records" / f"{spec['name']}.partial.json").unlink(missing_ok=True)
    print(json.dumps({k: v for k, v in rec.items() if k != "config"}), flush=True)


def stopped_record(partial: dict, run: Path) -> dict:
    """The record of a job stopped at the deadline: its ``partial`` record (written once
    compiled) completed from the seeds' metrics (steps trained, training wall time, last return).
    """
    steps, wall, final = 0, 0.0, {}
    for metrics in sorted(run.glob("seed*/metrics.jsonl")):
        rows = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
        if not rows:
            continue
        # a resumed run counts from its first update; wall_s runs from the start of training
        steps += int(rows[-1]["env_steps"] - rows[0]["env_steps"]
                     + partial["config"]["num_envs"] * partial["config"]["unroll_length"])
        wall = max(wall, float(rows[-1]["wall_s"]))
        returns = [r["episode_return"] for r in rows if r.get("episode_return") is not None]
        final[metrics.parent.name[len("seed"):]] = returns[-1] if returns else None
    return dict(partial, env_steps=steps, wall_s=wall,
                train_env_steps_per_s=steps / wall if wall else None, final_return=final,
                stopped_at_deadline=True)


# The device returns files of at most 16 MiB (and 8 files): each job's archive stays below this.
MAX_ARCHIVE_BYTES = 15 * 2**20
# Seeds per archive: an archive holds this many seeds' final checkpoints (with the optimiser
# state, about 1.8 MB each for CentipedeSix) beside their snapshots. Eight vmapped seeds come
# back as four archives, which with the log and records.json stay within the 8 files.
SEEDS_PER_ARCHIVE = 2


def _snapshots(run: Path) -> list[Path]:
    """The kept periodic checkpoints of a run, oldest first within each seed."""
    return sorted(run.glob("seed*/snapshots/step*"))


def slim_snapshots(run: Path) -> int:
    """Drop the optimiser state from every kept snapshot of ``run`` (in place).

    Snapshots are for evaluating along training; only the seed's final checkpoint is resumed
    from, and it keeps its optimiser state. A slim snapshot is a third of the size. Returns the
    number of snapshots rewritten.
    """
    from nervenet_jax.checkpoint import drop_optimizer  # jax imported, no GPU touched

    return sum(drop_optimizer(folder) for folder in _snapshots(run))


def seed_groups(run: Path, per_archive: int = SEEDS_PER_ARCHIVE) -> list[list[str]]:
    """The run's ``seed<k>`` folder names in groups of ``per_archive``, in seed order."""
    seeds = sorted((d.name for d in run.glob("seed*") if d.is_dir() and d.name[4:].isdigit()),
                   key=lambda name: int(name[4:]))
    return [seeds[i:i + per_archive] for i in range(0, len(seeds), per_archive)] or [[]]


def pack_run(run: Path, archive: Path, limit: int = MAX_ARCHIVE_BYTES,
             seeds: list[str] | None = None, shared: bool = True) -> int:
    """``run`` into ``archive`` (as ``runs/<name>``), below ``limit`` bytes.

    ``seeds`` (``seed<k>`` folder names) limits the archive to those seeds' folders; ``shared``
    adds what belongs to no seed (``best/``, ``config.json``, ``summary.json``). Unpacking every
    part into one folder gives the whole run back. When too large, every other kept snapshot is
    left out until it fits (the final checkpoints, ``best/`` and the metrics always go in).
    Returns the number of snapshots left out.
    """
    prefix = f"runs/{run.name}"
    wanted = None if seeds is None else set(seeds)
    dropped: set[str] = set()  # archive names of the snapshot folders left out

    def keep(info: tarfile.TarInfo) -> tarfile.TarInfo | None:
        if info.name in dropped:
            return None
        parts = info.name[len(prefix) + 1:].split("/") if info.name != prefix else []
        if wanted is not None and parts:
            top = parts[0]
            is_seed = top.startswith("seed") and top[4:].isdigit()
            if (is_seed and top not in wanted) or (not is_seed and not shared):
                return None
        return info

    snaps = [d for d in _snapshots(run) if wanted is None or d.relative_to(run).parts[0] in wanted]
    while True:
        with tarfile.open(archive, "w:gz") as tar:
            tar.add(run, arcname=prefix, filter=keep)
        kept = [f"{prefix}/{d.relative_to(run)}" for d in snaps]
        kept = [d for d in kept if d not in dropped]
        if archive.stat().st_size <= limit or not kept:
            return len(dropped)
        dropped.update(kept[::2])


def pack_job(run: Path, out: Path, limit: int = MAX_ARCHIVE_BYTES,
             per_archive: int = SEEDS_PER_ARCHIVE) -> dict[str, int]:
    """``run`` as ``runs-<job>.tar.gz`` (up to ``per_archive`` seeds) or, with more seeds, as
    ``runs-<job>-part<k>.tar.gz`` of ``per_archive`` seeds each, snapshots slimmed first.

    Returns archive name -> snapshots left out of it.
    """
    slim_snapshots(run)
    groups = seed_groups(run, per_archive)
    if len(groups) == 1:
        name = f"runs-{run.name}.tar.gz"
        return {name: pack_run(run, out / name, limit)}
    return {f"runs-{run.name}-part{k}.tar.gz":
            pack_run(run, out / f"runs-{run.name}-part{k}.tar.gz", limit, seeds=group,
                     shared=k == 0)
            for k, group in enumerate(groups)}


def pack(out: Path, clean: bool = False, per_archive: int = SEEDS_PER_ARCHIVE) -> None:
    """Each ``runs/<job>`` into its archive(s) (``pack_job``); the records into ``records.json``."""
    runs = out / "runs"
    if runs.exists() and any(not (r / "best").exists() for r in runs.iterdir()):
        os.environ["JAX_PLATFORMS"] = "cpu"  # the children are gone; stay off the GPU
        from nervenet_jax.driver import finalize
        for run in sorted(runs.iterdir()):
            if not (run / "best").exists():
                print(f"{run.name}: stopped early, best periodic checkpoint: seed "
                      f"{finalize(run)}", flush=True)
    for run in sorted(runs.iterdir()) if runs.exists() else []:
        for name, left_out in pack_job(run, out, per_archive=per_archive).items():
            if left_out:
                print(f"{name}: {left_out} snapshots left out of the archive (size limit)",
                      flush=True)
    records = out / "records"
    for partial in sorted(records.glob("*.partial.json")) if records.exists() else []:
        name = partial.name[:-len(".partial.json")]
        (records / f"{name}.json").write_text(json.dumps(
            stopped_record(json.loads(partial.read_text()), runs / name), indent=1))
        partial.unlink()
    recs = [json.loads(p.read_text()) for p in sorted(records.glob("*.json"))] \
        if records.exists() else []
    out.mkdir(parents=True, exist_ok=True)  # every job may have been skipped (already trained)
    (out / "records.json").write_text(json.dumps(recs, indent=1))
    if clean:  # the device returns at most 8 files: keep only the archive and the records
        shutil.rmtree(runs, ignore_errors=True)
        shutil.rmtree(out / "records", ignore_errors=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--plan", choices=sorted(PLANS))
    p.add_argument("--out", required=True)
    p.add_argument("--deadline-s", type=float, default=560)
    p.add_argument("--parallel", type=int, default=2)
    p.add_argument("--mem-fraction", type=float, default=0.45)
    p.add_argument("--resume", help="folder holding runs/<job>/seed*/ of an earlier (stopped) "
                   "call: those jobs continue from their checkpoints up to the plan's steps")
    p.add_argument("--seeds-per-archive", type=int, default=SEEDS_PER_ARCHIVE,
                   help="seeds per returned archive (more for small checkpoints: the device "
                   "returns at most 8 files)")
    p.add_argument("--job", help=argparse.SUPPRESS)
    args = p.parse_args()
    out = Path(args.out)
    if args.job:
        run_job(json.loads(args.job), out)
        return
    if not args.plan:
        p.error("--plan is required")
    start = time.perf_counter()
    pending, running = [with_resume(s, args.resume) for s in PLANS[args.plan]], []
    pending = [s for s in pending if s is not None]
    env = dict(os.environ, XLA_PYTHON_CLIENT_MEM_FRACTION=str(args.mem_fraction),
               PRETRAIN_PARALLEL=str(args.parallel), PYTHONUNBUFFERED="1")
    while pending or running:
        running = [(s, pr) for s, pr in running if pr.poll() is None]
        while pending and len(running) < args.parallel:
            spec = pending.pop(0)
            print(f"[{time.perf_counter() - start:6.1f} s] start {spec['name']}", flush=True)
            running.append((spec, subprocess.Popen(
                [sys.executable, __file__, "--out", str(out), "--job", json.dumps(spec)],
                env=env)))
        if time.perf_counter() - start > args.deadline_s:
            for spec, pr in running:
                print(f"deadline: stopping {spec['name']}", flush=True)
                pr.kill()
            break
        time.sleep(2)
    for spec in pending:
        print(f"not started (deadline): {spec['name']}", flush=True)
    pack(out, clean=True, per_archive=args.seeds_per_archive)
    print(f"done in {time.perf_counter() - start:.1f} s", flush=True)


if __name__ == "__main__":
    main()
