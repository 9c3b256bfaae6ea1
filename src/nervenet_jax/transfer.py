"""Zero-shot and fine-tuned structure transfer of a checkpoint (paper section 5.2)."""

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

from nervenet_jax import checkpoint, driver, evaluate, factory
from nervenet_jax.config import TrainConfig
from nervenet_jax.ppo import init_stats
from nervenet_jax.train import Hyper, runs_batching, stack_inits


def zero_shot(ckpt: checkpoint.Checkpoint, target: str, scheme: str | None, episodes: int,
              seed: int, profile: str, max_steps: int, backend: str = "auto") -> dict[str, Any]:
    """The checkpoint's policy on ``target`` without further training, over ``episodes``."""
    policy = evaluate.policy_for(ckpt, target, scheme, profile, max_steps)
    return evaluate.evaluate(policy, episodes, seed=seed, backend=backend)


# The fields a fine-tuning run may change; the network's own shape comes from the checkpoint.
FINETUNE_FIELDS = ("num_envs", "unroll_length", "num_minibatches", "update_epochs", "gamma",
                   "gae_lambda", "clip_eps", "entropy_coef", "kl_target", "learning_rate",
                   "lr_schedule", "profile", "max_episode_steps", "batch_mode",
                   "reset_pool", "checkpoint_every", "value_warmup")


def finetune(ckpts: checkpoint.Checkpoint | Sequence[checkpoint.Checkpoint], target: str,
             scheme: str | None, steps: int, seed: int, out: Path | None,
             overrides: dict[str, Any] | None = None, scratch: bool = False,
             labels: Sequence[int] | None = None,
             log: Callable[[str], None] | None = None,
             batching: str | None = None, iterations_per_call: int = 0) -> dict[str, Any]:
    """Continue PPO on ``target`` from the transferred weights; returns the learning curves.

    ``ckpts`` is one checkpoint or several (the pre-trained seeds of one run, ``labels`` their
    seed numbers), fine-tuned together in one program (``batching``: ``vmap`` or ``map``,
    default ``train.runs_batching()``: vmapped except on CPU): ``curve`` is the mean return over
    them per iteration, ``curves`` each one's. ``overrides`` changes training fields of the
    checkpoint's config (``FINETUNE_FIELDS``); ``scratch`` also trains as many fresh
    initialisations on the same environment keys (``scratch_curve`` / ``scratch_curves``), the
    baseline of the paper's fine-tuning figures, as further runs of the same program (vmapped:
    one run over twice the batch instead of two runs one after the other). ``out`` receives
    the fine-tuned checkpoint and its metrics (one ``seed<k>/`` folder each for several
    checkpoints). ``log`` receives progress lines: the start, about every tenth of the
    iterations, and the end. ``iterations_per_call`` N > 0 trains in calls of N iterations
    that return their metrics (``driver.compile_runs``; JAX's persistent compilation cache
    can keep them), 0 as one program reporting by host callbacks (``make_train``).
    """
    ckpts = [ckpts] if isinstance(ckpts, checkpoint.Checkpoint) else list(ckpts)
    labels = list(labels) if labels is not None else list(range(len(ckpts)))
    if not ckpts or len(labels) != len(ckpts):
        raise ValueError(f"give one label per checkpoint: {len(ckpts)} checkpoints, labels "
                         f"{labels}")
    several = [c.config.env.name for c in ckpts if c.config.env.multi]
    if several:
        raise ValueError(f"fine-tuning starts from a checkpoint of one body; {several[0]} is "
                         "several: evaluate it zero-shot (nervenet-jax evaluate CKPT --env "
                         "NAME), or train on to more steps with nervenet-jax train --resume")
    bad = sorted(set(overrides or {}) - set(FINETUNE_FIELDS))
    if bad:
        raise ValueError(f"fine-tuning cannot change {bad} (the network comes from the "
                         f"checkpoint); allowed: {list(FINETUNE_FIELDS)}")
    net_cfgs = {json.dumps(c.config.replace(total_steps=1, env=target, seeds=(0,)).to_dict(),
                           sort_keys=True) for c in ckpts}
    if len(net_cfgs) > 1:
        raise ValueError("the checkpoints were trained with different configs; fine-tune "
                         "seeds of one run together, or each checkpoint on its own")
    cfg = ckpts[0].config.replace(env=target, total_steps=steps, seeds=tuple(labels),
                                  **(overrides or {})).validate()
    policies = [evaluate.policy_for(c, target, scheme, cfg.env.profile,
                                    cfg.env.max_episode_steps) for c in ckpts]
    setup = factory.make_setup(cfg)
    n = len(ckpts)
    runs = 2 * n if scratch else n  # the from-scratch runs ride in the same vmapped program
    rows: dict[int, list[dict]] = {k: [] for k in range(runs)}
    say = log or (lambda _: None)
    every = max(1, cfg.num_iterations // 10)
    t0 = time.perf_counter()
    what = "fine-tuning and from scratch" if scratch else "fine-tuning"

    batching = batching or runs_batching()
    reported: set[int] = set()

    def on_metrics(run: int, it: int, m: dict, seconds: float | None = None) -> None:
        """``it`` counts from 1: the iterations done."""
        rows[run].append(dict(m, iteration=it))
        if it % every:
            return
        head = f"{what} {target}: iteration {it}/{cfg.num_iterations}, "
        if batching == "map":  # the runs go one after another: report each
            label = labels[run] if run < n else f"{labels[run - n]} from scratch"
            say(f"{head}run {run + 1}/{runs} (seed {label}), {int(m['env_steps'])} steps, "
                f"return {_last_return(rows[run], it):.1f}, {time.perf_counter() - t0:.0f} s")
            return
        # vmapped runs report in no fixed order: the line waits for the last of them
        if it in reported or any(len(rows[k]) < it for k in range(runs)):
            return
        reported.add(it)
        tuned = {k: rows[k] for k in range(n)}
        line = (f"{head}{int(m['env_steps'])} steps per run, mean return "
                f"{_mean_return(tuned, it):.1f}")
        if scratch:
            fresh = {k: rows[k] for k in range(n, runs)}
            line += f" (from scratch {_mean_return(fresh, it):.1f})"
        say(f"{line}, {time.perf_counter() - t0:.0f} s")

    together = "vmapped" if batching == "vmap" else "one after another in one program (CPU)"
    compiled = (f"in calls of {min(iterations_per_call, cfg.num_iterations)} iterations, "
                "compiled first" if iterations_per_call else "the first iteration includes the "
                "compile")
    say(f"{what} {target}: {runs} run(s) x {cfg.num_iterations} iterations of "
        f"{cfg.steps_per_iteration} steps, {together} ({compiled})")
    say(f"{what} {target}: {settings_line(cfg, overrides or {})}")
    base = jax.random.PRNGKey(seed)
    keys = jnp.stack([base if n == 1 else jax.random.fold_in(base, k) for k in range(n)])
    inits = [(p.params, p.obs_stats) for p in policies]
    if scratch:  # fresh initialisations, trained on the same environment keys
        inits += [(setup.network.init(jax.random.fold_in(keys[k], 1)),
                   init_stats(setup.padded.observation_size)) for k in range(n)]
        keys = jnp.concatenate([keys, keys])
    args = (keys, Hyper.per_run(cfg, runs), stack_inits(inits))
    state = driver.compile_runs(cfg, args, on_metrics, None, setup, iterations_per_call,
                                batching).go()
    jax.block_until_ready(state.params)
    result = _curves(rows, labels, "")
    if scratch:
        result.update(_curves({k: rows[n + k] for k in range(n)}, labels, "scratch_"))
    if out is not None:
        graph = setup.graph.to_dict()
        for k, label in enumerate(labels):
            folder = out if n == 1 else out / f"seed{label}"
            params = jax.tree_util.tree_map(lambda x, k=k: x[k], state.params)
            stats = jax.tree_util.tree_map(lambda x, k=k: x[k], state.obs_stats)
            checkpoint.save(folder, cfg, params, stats, graph=graph,
                            source=ckpts[k].config.env.name,
                            seed=label, final_return=result["curves"][k][-1][1])
            (folder / "metrics.jsonl").write_text(
                "".join(json.dumps(r) + "\n" for r in rows[k]))
    say(f"{what} {target}: done in {time.perf_counter() - t0:.0f} s")
    return result


SHOWN_SETTINGS = ("profile", "num_envs", "unroll_length", "learning_rate", "lr_schedule",
                  "gae_lambda", "value_warmup")


def settings_line(cfg: TrainConfig, overrides: dict[str, Any]) -> str:
    """The fine-tuning settings a user most often needs to see, each marked where a flag set it.

    The rest come from the checkpoint's config, the settings of its last training run (a
    checkpoint resumed under ``faithful`` physics fine-tunes under ``faithful`` by default).
    """
    flat = cfg.flat()
    shown = ", ".join(f"{k}={flat[k]}{'*' if k in overrides else ''}" for k in SHOWN_SETTINGS)
    return f"settings {shown} (* set by a flag; the others are the checkpoint's, from its last run)"


def _last_return(rows: list[dict], it: int) -> float:
    """One run's return of the latest iteration up to ``it`` (counted from 1) in which an
    episode ended: long episodes end in few iterations (NaN before the first)."""
    for r in reversed(rows):
        if r["iteration"] <= it and not math.isnan(r["episode_return"]):
            return float(r["episode_return"])
    return math.nan


def _mean_return(rows: dict[int, list[dict]], it: int) -> float:
    """The runs' mean of ``_last_return`` at iteration ``it`` (runs with none yet left out)."""
    vals = [_last_return(run, it) for run in rows.values()]
    vals = [v for v in vals if not math.isnan(v)]
    return float(np.mean(vals)) if vals else math.nan


def _curve(rows: list[dict]) -> list[tuple[float, float | None]]:
    return [(r["env_steps"], None if math.isnan(r["episode_return"]) else r["episode_return"])
            for r in rows]


def _curves(rows: dict[int, list[dict]], labels: list[int], prefix: str) -> dict[str, Any]:
    """``curve`` (mean over runs of each iteration's return, ignoring runs with none yet),
    ``curves`` (one per run) and ``seeds`` (the runs' labels), keys prefixed by ``prefix``."""
    per_run = [_curve(rows[k]) for k in range(len(labels))]
    mean = []
    for points in zip(*per_run, strict=True):
        ys = [y for _, y in points if y is not None]
        mean.append((points[0][0], float(np.mean(ys)) if ys else None))
    return {f"{prefix}curve": mean, f"{prefix}curves": per_run, f"{prefix}seeds": labels}


def _mean_row(results: list[dict[str, Any]], labels: list[int]) -> dict[str, Any]:
    """One table row from per-seed evaluations: numeric fields averaged, the rest from the
    first, each seed's own under ``per_seed``."""
    if len(results) == 1:
        return dict(results[0])
    row = {k: (float(np.mean([r[k] for r in results]))
               if isinstance(v, (int, float)) and not isinstance(v, bool) else v)
           for k, v in results[0].items()}
    row["reward_seed_std"] = float(np.std([r["reward_mean"] for r in results]))
    row["per_seed"] = [dict(r, seed=s) for r, s in zip(results, labels, strict=True)]
    return row


def _seed_rows(row: dict[str, Any], labels: list[int]) -> list[dict[str, Any]]:
    """A row's per-seed evaluations (a one-seed row is its own)."""
    if "per_seed" in row:
        return [dict(r) for r in row["per_seed"]]
    own = {k: v for k, v in row.items() if k not in ("target", "scheme", "finetune")}
    return [dict(own, seed=labels[0])]


def merge_tables(tables: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One table from transfer tables of other seeds of the same source and model (separate
    processes, each ``run`` with its own ``seeds``): zero-shot rows averaged over all seeds as
    ``run`` does, fine-tuning curves concatenated and their mean recomputed (the from-scratch
    curves kept only where every table has them)."""
    if not tables:
        raise ValueError("merge_tables needs at least one transfer table")
    first = tables[0]
    for t in tables[1:]:
        for key in ("source", "model", "profile", "episodes"):
            if t[key] != first[key]:
                raise ValueError(f"cannot merge transfer tables with different {key!r}: "
                                 f"{first[key]!r} and {t[key]!r}; merge runs of one source")
    labels = [s for t in tables for s in t["seeds"]]
    if len(set(labels)) != len(labels):
        raise ValueError(f"seeds {labels} repeat across the tables; merge disjoint seeds only")
    keys = [[(r["target"], r["scheme"]) for r in t["rows"]] for t in tables]
    if any(k != keys[0] for k in keys):
        raise ValueError("the tables have different rows (targets or models); run the same "
                         "--to and --models for every seed")
    rows = []
    for i, (target, scheme) in enumerate(keys[0]):
        parts = [t["rows"][i] for t in tables]
        if scheme == "random":  # the same random baseline in each table: keep the first
            rows.append(dict(parts[0]))
            continue
        evals = [r for p, t in zip(parts, tables, strict=True) for r in _seed_rows(p, t["seeds"])]
        row = {"target": target, "scheme": scheme,
               **_mean_row([{k: v for k, v in r.items() if k != "seed"} for r in evals],
                           labels)}
        fts = [p.get("finetune") for p in parts]
        if all(fts):
            merged = {}
            for prefix in ("", "scratch_"):
                if not all(f"{prefix}curve" in f for f in fts):
                    continue
                per_run = [c for f in fts for c in (f.get(f"{prefix}curves")
                                                    or [f[f"{prefix}curve"]])]
                runs = {k: [{"env_steps": x, "episode_return": math.nan if y is None else y}
                            for x, y in c] for k, c in enumerate(per_run)}
                n = min(len(c) for c in runs.values())
                runs = {k: rs[:n] for k, rs in runs.items()}
                merged.update(_curves(runs, labels, prefix))
            row["finetune"] = merged
        rows.append(row)
    return dict(first, seeds=labels, rows=rows)


def load_sources(source: str, seeds: str | Sequence[int] | None = None,
                 xml: str | None = None) -> tuple[list[checkpoint.Checkpoint], list[int]]:
    """The checkpoints to transfer and their seed labels: the best one of ``source``
    (``seeds=None``), or its ``seed<k>/`` checkpoints (``'all'`` or a list of seeds); ``xml``
    locates the MJCF file of a run trained with ``--xml``."""
    if seeds is None:
        ck = checkpoint.load(source, xml)
        return [ck], [int(ck.meta.get("seed") or 0)]
    picked = checkpoint.load_seeds(source, None if seeds == "all" else list(seeds), xml)
    return list(picked.values()), list(picked)


def run(source: str, targets: Sequence[str], models: str | None = None, episodes: int = 100,
        finetune_steps: int = 0, out: str | None = None, seed: int = 0,
        profile: str = "faithful", max_steps: int = 1000, backend: str = "auto",
        finetune_overrides: dict[str, Any] | None = None,
        scratch: bool = False, seeds: str | Sequence[int] | None = None,
        log: Callable[[str], None] | None = None, iterations_per_call: int = 0,
        xml: str | None = None) -> dict[str, Any]:
    """Zero-shot rows (and fine-tuning curves) from checkpoint ``source`` to each target.

    ``seeds`` (``'all'`` or a list) takes those pre-trained seeds of the run directory
    ``source`` instead of its best checkpoint: zero-shot numbers are then means over them (each
    seed's under ``per_seed``), and they are fine-tuned together, vmapped. ``log`` receives a
    progress line per evaluation and during each fine-tuning run; ``iterations_per_call`` is
    ``finetune``'s; ``xml`` locates the MJCF file of a source trained with ``--xml``. A target
    may be an MJCF file: a NerveNet or TreeNet drives it when its node kinds are ones the
    checkpoint knows.
    """
    say = log or (lambda _: None)
    ckpts, labels = load_sources(source, seeds, xml)
    model = ckpts[0].config.network.model
    schemes: list[str | None]
    if model == "mlp":
        schemes = [s for s in (models or "mlpaa,mlpp").split(",") if s]
    else:
        schemes = [None]
    table: dict[str, Any] = {"source": ckpts[0].config.env.name, "model": model,
                             "profile": profile, "episodes": episodes, "seeds": labels,
                             "rows": []}
    for target in targets:
        for scheme in schemes:
            shots = []
            for c, label in zip(ckpts, labels, strict=True):
                t0 = time.perf_counter()
                shots.append(zero_shot(c, target, scheme, episodes, seed, profile, max_steps,
                                       backend))
                say(f"zero-shot {target} {scheme or model} seed {label}: reward "
                    f"{shots[-1]['reward_mean']:.1f} over {episodes} episodes on "
                    f"{shots[-1]['backend']}, {time.perf_counter() - t0:.1f} s")
            row = {"target": target, "scheme": scheme or model, **_mean_row(shots, labels)}
            if finetune_steps > 0:
                sub = Path(out) / f"finetune-{target}-{scheme or model}" if out else None
                row["finetune"] = finetune(ckpts, target, scheme, finetune_steps, seed, sub,
                                           finetune_overrides, scratch, labels, log,
                                           iterations_per_call=iterations_per_call)
            table["rows"].append(row)
        rand = evaluate.evaluate(evaluate.random_policy(target, profile, max_steps), episodes,
                                 seed=seed, backend=backend)
        table["rows"].append({"target": target, "scheme": "random", **rand})
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "transfer.json").write_text(json.dumps(table, indent=1))
    return table
