"""Figure 5.1: NerveNet, MLP and TreeNet on Gymnasium's eight MuJoCo tasks, 3 seeds each.

    python experiments/figure51.py train --tasks InvertedPendulumPaper,Reacher --steps 1e6
    python experiments/figure51.py record runs/figure51/nervenet-Reacher   # a run made elsewhere
    python experiments/figure51.py plot    # the records -> docs/figure51.png and a table
    python experiments/figure51.py train --tasks Reacher --models nervenet-1,nervenet-2
    python experiments/figure51.py plot --figure 5.11   # NerveNet-MLP / -1 / -2: docs/figure511.png
    python experiments/figure51.py train --recipe gpu --tasks HalfCheetah   # the longer budget
    python experiments/figure51.py plot --figure 5.1-gpu

``train`` trains each (task, model) with its seeds in one program (``driver.run_training``,
runs under ``runs/figure51/<model>-<task>``) by the paper's recipe (Table A.1: 2,048 steps per
update as 32 envs x 64, 10 epochs of 32 minibatches, gamma 0.99, lambda 0.95, clip 0.2, the
adaptive learning rate from 3e-4; Gymnasium's own physics) and writes its record. ``record``
writes the record of a finished run folder. A record,
``benchmarks/results/figure51/<model>-<task>.json``, keeps every seed's training curve (env
steps, mean return of the episodes finished in each update), its final training return (the
mean over the last 10% of updates, as ``train`` reports it) and a deterministic evaluation of
its final checkpoint (C MuJoCo, the task's physics, 10 episodes, evaluation seed 0). A run
killed part way resumes where it stopped when ``train`` is run again on the same ``--runs``;
its record's ``compile_s`` and ``wall_s`` are then those of the last part
(``resumed_from_steps`` says where that part began).

``--recipe gpu`` is the longer budget, made for one GPU: 20M env steps per seed by default,
2,048 envs x 16 steps per update (32,768 steps), 4 epochs of 8 minibatches, the same PPO
settings otherwise, the same physics; its runs live under ``runs/figure51-gpu/``, its records
under ``benchmarks/results/figure51/gpu/``, its table in the ``figure:5.1-gpu`` block.
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))  # zero_shot, the sibling script it writes through

TASKS = ("InvertedPendulumPaper", "InvertedDoublePendulum", "Reacher", "Swimmer", "HalfCheetah",
         "Hopper", "Walker2d", "Ant")
MODELS = ("mlp", "treenet", "nervenet")
# Figure 5.11: NerveNet's value variants (``nervenet`` is NerveNet-MLP, the default value head).
VARIANTS = {"nervenet-1": {"model": "nervenet", "value": "shared"},
            "nervenet-2": {"model": "nervenet", "value": "gnn"}}
FIGURE511 = ("nervenet", "nervenet-1", "nervenet-2")
LABELS = {"nervenet": "NerveNet-MLP", "nervenet-1": "NerveNet-1", "nervenet-2": "NerveNet-2"}
RECIPE = dict(num_envs=32, unroll_length=64, num_minibatches=32, update_epochs=10,
              profile="faithful", checkpoint_every=10)
# the longer budget on one GPU: a wide batch, few small-minibatch passes (the paper's recipe
# spends its time in 320 minibatch steps per 2,048 env steps, which no GPU speeds up)
GPU_RECIPE = dict(num_envs=2048, unroll_length=16, num_minibatches=8, update_epochs=4,
                  profile="faithful", checkpoint_every=10)
RECIPES = {"paper": RECIPE, "gpu": GPU_RECIPE}
DEFAULT_STEPS = {"paper": 1e6, "gpu": 2e7}
RECORDS = Path("benchmarks/results/figure51")
RECORDS_OF = {"paper": RECORDS, "gpu": RECORDS / "gpu"}
RUNS_OF = {"paper": Path("runs/figure51"), "gpu": Path("runs/figure51-gpu")}
EVAL_EPISODES = 10


def read_rows(path: Path) -> list[dict]:
    """The metrics rows of one seed (``metrics.jsonl`` or its gzipped copy)."""
    plain, packed = path / "metrics.jsonl", path / "metrics.jsonl.gz"
    text = plain.read_text() if plain.exists() else gzip.decompress(packed.read_bytes()).decode()
    return [json.loads(x) for x in text.splitlines() if x.strip()]


def settings_of(name: str) -> dict:
    """The config settings of a model name of the figures (a model, or a NerveNet variant)."""
    if name in VARIANTS:
        return dict(VARIANTS[name])
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; known: {', '.join(MODELS + tuple(VARIANTS))}")
    return {"model": name}


def name_of(network: dict) -> str:
    """The figures' name of a run's network block: ``nervenet-1`` / ``-2`` for the value
    variants, else the model."""
    for name, want in VARIANTS.items():
        if all(network.get(k) == v for k, v in want.items()):
            return name
    return network["model"]


def record_of(folder: Path, episodes: int = EVAL_EPISODES) -> dict:
    """The record of a finished run folder: curves, final training returns, evaluations."""
    from nervenet_jax import checkpoint, driver, evaluate

    cfg = json.loads((folder / "config.json").read_text())
    seeds = [int(s) for s in cfg["seeds"]]
    summary = json.loads((folder / "summary.json").read_text())
    curves, final, scored = {}, {}, {}
    for s in seeds:
        rows = read_rows(folder / f"seed{s}")
        curves[str(s)] = [[int(r["env_steps"]), r.get("episode_return")] for r in rows]
        final[str(s)] = driver.recent_return(rows)
        policy = evaluate.policy_for(checkpoint.load(folder / f"seed{s}"))
        scored[str(s)] = evaluate.evaluate(policy, episodes, deterministic=True,
                                         seed=0)["reward_mean"]
    flat = cfg["config"]
    return {"task": flat["env"]["name"], "model": name_of(flat["network"]), "seeds": seeds,
            "env_steps_per_seed": max(c[-1][0] for c in curves.values()),
            "device": summary["device"], "compile_s": summary["compile_s"],
            "wall_s": summary["wall_s"],
            "resumed_from_steps": summary.get("resumed_from_steps"),
            "config": flat, "final_return": final,
            "final_return_mean": float(np.mean(list(final.values()))),
            "final_return_std": float(np.std(list(final.values()))),
            "eval_episodes": episodes, "eval_return": scored,
            "eval_return_mean": float(np.mean(list(scored.values()))), "curves": curves}


def train(task: str, model: str, steps: int, seeds: list[int], runs: Path,
          recipe: str = "paper") -> Path:
    """Train one (task, model) by ``recipe`` (``RECIPES``); returns its run folder. A folder
    that holds a killed run of the pair resumes it on to ``steps`` per seed (a finished one is
    left as is)."""
    from nervenet_jax import driver
    from nervenet_jax.config import TrainConfig

    driver.use_compile_cache(driver.default_compile_cache())
    config = TrainConfig.from_flat(env=task, total_steps=steps, seeds=tuple(seeds),
                                   **settings_of(model), **RECIPES[recipe])
    folder = runs / f"{model}-{task}"
    resume, done = driver.resume_point(folder, seeds)
    if done >= steps:
        print(f"[{model} {task}] already at {done} steps per seed", file=sys.stderr, flush=True)
        return folder
    if resume:
        config = next(iter(resume.values())).config.replace(total_steps=steps - done)
        print(f"[{model} {task}] resuming at {done} steps per seed", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    res = driver.run_training(config, folder, on_compiled=lambda s: print(
        f"[{model} {task}] compiled in {s:.0f} s", file=sys.stderr, flush=True),
        resume=resume, target_steps=steps)
    print(f"[{model} {task}] {steps - done} steps x {len(seeds)} seeds in "
          f"{time.perf_counter() - t0:.0f} s; final returns "
          f"{[round(v['final_return'], 1) for v in res['seeds'].values()]}",
          file=sys.stderr, flush=True)
    return folder


def write(rec: dict, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{rec['model']}-{rec['task']}.json"
    path.write_text(json.dumps(rec, indent=1))
    return path


def load_records(folder: Path) -> dict[tuple[str, str], dict]:
    recs = [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))]
    return {(r["task"], r["model"]): r for r in recs}


def table(recs: dict[tuple[str, str], dict], models: tuple[str, ...] = MODELS) -> str:
    """Markdown: per task and model, the seeds' mean final training return (+- std over seeds)
    and the deterministic evaluation's mean."""
    label = (lambda m: LABELS[m]) if models == FIGURE511 else str
    head = "| task | steps per seed | " + " | ".join(
        f"{label(m)} (train / eval)" for m in models) + " |"
    lines = [head, "|" + " --- |" * (2 + len(models))]
    for task in TASKS:
        row = [r for (t, m), r in recs.items() if t == task and m in models]
        if not row:
            continue
        cells = []
        for m in models:
            r = recs.get((task, m))
            cells.append("-" if r is None else f"{r['final_return_mean']:.1f} +- "
                         f"{r['final_return_std']:.1f} / {r['eval_return_mean']:.1f}")
        steps = max(r["env_steps_per_seed"] for r in row)
        lines.append(f"| {task} | {steps / 1e6:.2g}M | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def mean_curve(curves: dict[str, list]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Env steps, mean and std over seeds of a record's training curves, each seed's last
    return carried over the updates in which it finished no episode (as ``nervenet-jax plot``
    draws a run), so a task whose episodes all end together (Swimmer) still draws a line."""
    from nervenet_jax.plotting import curve

    seeds = [curve([{"env_steps": x, "episode_return": y} for x, y in c], "episode_return")
             for c in curves.values()]
    n = min(len(x) for x, _ in seeds)
    ys = np.stack([y[:n] for _, y in seeds])
    with warnings.catch_warnings():  # updates before any seed's first episode are all-NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return seeds[0][0][:n], np.nanmean(ys, 0), np.nanstd(ys, 0)


def plot(recs: dict[tuple[str, str], dict], out: Path, models: tuple[str, ...] = MODELS) -> None:
    """One panel per task: each model's mean training curve over seeds, +- one std."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t in TASKS if any(k[0] == t and k[1] in models for k in recs)]
    cols = min(4, len(tasks))
    rows = -(-len(tasks) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
    colours = {"mlp": "tab:blue", "treenet": "tab:green", "nervenet": "tab:red",
               "nervenet-1": "tab:purple", "nervenet-2": "tab:orange"}
    for ax, task in zip(axes.flat, tasks):
        for m in models:
            r = recs.get((task, m))
            if r is None:
                continue
            x, mean, std = mean_curve(r["curves"])
            ax.plot(x, mean, color=colours[m], lw=1.2,
                    label=LABELS[m] if models == FIGURE511 else m)
            ax.fill_between(x, mean - std, mean + std, color=colours[m], alpha=0.2, lw=0)
        ax.set_title(task, fontsize=10)
        ax.set_xlabel("env steps")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    for ax in list(axes.flat)[len(tasks):]:
        ax.axis("off")
    axes.flat[0].set_ylabel("training return")
    axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="train and record (task, model) pairs")
    t.add_argument("--tasks", default=",".join(TASKS))
    t.add_argument("--models", default=",".join(MODELS))
    t.add_argument("--recipe", choices=sorted(RECIPES), default="paper",
                   help="paper: Table A.1's, 1M steps; gpu: the longer budget, 20M steps")
    t.add_argument("--steps", type=float, default=None,
                   help="env steps per seed (default 1e6 for paper, 2e7 for gpu)")
    t.add_argument("--seeds", default="0,1,2")
    t.add_argument("--runs", type=Path, default=None,
                   help="default runs/figure51 (paper) or runs/figure51-gpu (gpu)")
    r = sub.add_parser("record", help="write the records of finished run folders")
    r.add_argument("folders", nargs="+", type=Path)
    g = sub.add_parser("plot", help="the records -> a figure and a markdown table")
    g.add_argument("--figure", choices=("5.1", "5.1-gpu", "5.11"), default="5.1",
                   help="5.1: MLP, TreeNet, NerveNet; 5.1-gpu: the same on the gpu recipe's "
                   "records; 5.11: NerveNet's value variants")
    g.add_argument("--out", type=Path, default=None,
                   help="default docs/figure51.png, figure51-gpu.png or figure511.png")
    g.add_argument("--docs", type=Path, default=Path("docs/results.md"),
                   help="the markdown file whose <!-- figure:5.1 --> (5.1-gpu, 5.11) block "
                   "takes the table")
    for q in (t, r, g):
        q.add_argument("--records", type=Path, default=None,
                       help=f"default {RECORDS} ({RECORDS_OF['gpu']} for the gpu recipe)")
    r.add_argument("--recipe", choices=sorted(RECIPES), default="paper",
                   help="which records folder is the default")
    args = p.parse_args()
    if args.cmd == "train":
        seeds = [int(s) for s in args.seeds.split(",")]
        steps = int(args.steps or DEFAULT_STEPS[args.recipe])
        runs, records = args.runs or RUNS_OF[args.recipe], args.records or RECORDS_OF[args.recipe]
        for task in args.tasks.split(","):
            for model in args.models.split(","):
                folder = train(task, model, steps, seeds, runs, args.recipe)
                print(write(record_of(folder), records))
    elif args.cmd == "record":
        for folder in args.folders:
            print(write(record_of(folder), args.records or RECORDS_OF[args.recipe]))
    else:
        gpu = args.figure == "5.1-gpu"
        recs = load_records(args.records or RECORDS_OF["gpu" if gpu else "paper"])
        models = FIGURE511 if args.figure == "5.11" else MODELS
        out = args.out or Path(f"docs/figure{args.figure.replace('.', '')}.png")
        plot(recs, out, models)
        block = table(recs, models)
        from zero_shot import write_block

        write_block(args.docs, args.figure, f"<!-- figure:{args.figure} -->\n{block}\n"
                    f"<!-- /figure:{args.figure} -->", tag="figure")
        print(block)


if __name__ == "__main__":
    main()
