"""Table 5.2: one policy for five walkers against one policy per walker, from the records.

    python experiments/table52.py    # the tables; writes benchmarks/results/multitask/table52.json
    python experiments/table52.py --plot docs/walkers_table52.png    # and the training curves

Rewards are means over 3 seeds of 100 episodes per seed and walker (``faithful`` physics, C
MuJoCo, evaluation seed 0), from the records of ``experiments/multitask.py`` (run on
``checkpoints/<model>/Walkers`` and on each ``checkpoints/<model>/<Walker>``). The ratios
are the paper's: the multi-task run's training return (the mean of its last 40 iterations,
over seeds) divided by the single-walker runs' training return over the 40 iterations that end
at the same env steps per walker; both runs share the recipe (256 envs of each body, 8
steps, ``fast`` physics).
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from nervenet_jax.plotting import curve, read_metrics

WALKERS = ("WalkerHalfHumanoid", "WalkerHopper", "WalkerOstrich", "WalkerWolf", "WalkerHorse")
RESULTS = Path("benchmarks/results")
RUNS = RESULTS / "runs"
# per model: (multi-task model name, its run's records, single-walker model name)
SETS = {
    "NerveNet": ("nervenet", "h200-nervenet-Walkers-fast-1.76M", "nervenet"),
    "MLP": ("mlp-sharing", "h200-mlp-sharing-Walkers-fast-3.89M", "mlp"),
}
# the paper's other multi-task models, and NerveNet by its appendix A.4 recipe (label
# nervenet-a4): rows only where a multi-task run's records exist
# (``benchmarks/results/runs/<card>-<label>-Walkers-fast*``, the newest by name)
OPTIONAL = {"TreeNet": ("treenet", "treenet"), "MLP-aggregation": ("mlp-aggregation", "mlp"),
            "NerveNet (A.4)": ("nervenet-a4", "nervenet")}
# Table 5.2 of the paper: multi-task reward and multi / single ratio per walker
PAPER = {
    "NerveNet": ((2536.5, 2113.6, 1714.6, 2054.5, 2343.6), (0.963, 1.018, 0.988, 1.059, 1.064)),
    "MLP": ((1775.8, 1369.6, 1198.9, 1249.2, 2084.1), (0.577, 0.620, 0.482, 0.545, 0.697)),
    "TreeNet": ((237.8, 417.3, 224.1, 247.0, 223.3), (0.793, 0.980, 0.574, 1.412, 0.992)),
    "MLP-aggregation": (None, None),
    "NerveNet (A.4)": (None, None),  # the paper's NerveNet row is this recipe's
}
LAST = 40  # iterations averaged, as the paper's "reward of the last 40 iterations"


def training_return(run: Path, metric: str, until: float | None = None) -> tuple[float, float]:
    """Mean over seeds of ``metric`` over the last ``LAST`` iterations (those at or before
    ``until`` env steps), and the env steps where they end."""
    ends, values = [], []
    for rows in read_metrics(run).values():
        x, y = curve(rows, metric)
        keep = x <= until if until is not None else np.ones_like(x, bool)
        values.append(float(np.nanmean(y[keep][-LAST:])))
        ends.append(float(x[keep][-1]))
    return float(np.mean(values)), min(ends)


def single_run(model: str, walker: str) -> Path | None:
    """The single-walker run of ``model`` on ``walker`` (``<card>-<model>-<walker>-fast``, the
    newest by name), or None."""
    runs = sorted(RUNS.glob(f"*-{model}-{walker}-fast"))
    return runs[-1] if runs else None


def last_steps(run: Path) -> float:
    """The env steps of a run's shortest seed."""
    return min(float(curve(rows, "env_steps")[1][-1]) for rows in read_metrics(run).values())


def evaluated(path: Path, walker: str) -> float | None:
    """Mean over seeds of the 100-episode reward from a record, or None where it is missing."""
    if not path.exists():
        return None
    return float(json.loads(path.read_text())["mean"][walker])


def sets() -> dict[str, tuple[str, str, str]]:
    """``SETS`` and the ``OPTIONAL`` sets whose multi-task run has records here."""
    found = dict(SETS)
    for name, (multi_model, single_model) in OPTIONAL.items():
        runs = sorted(RUNS.glob(f"*-{multi_model}-Walkers-fast*"))
        if runs:
            found[name] = (multi_model, runs[-1].name, single_model)
    return found


def build() -> dict:
    """Every cell of the tables: rewards, zero-shot, steps and ratios per model and walker."""
    out = {}
    for name, (multi_model, multi_run, single_model) in sets().items():
        multi_rec = RESULTS / "multitask" / f"{multi_model}-Walkers.json"
        row: dict = {"multi_model": multi_model, "single_model": single_model, "walkers": {}}
        if multi_rec.exists():
            rec = json.loads(multi_rec.read_text())
            row["multi_steps_per_body"] = rec["env_steps_per_body"]
            row["zero_shot_kangaroo"] = rec["mean"].get("WalkerKangaroo")
        for w in WALKERS:
            metric = f"{w}/episode_return"
            multi_train, steps = training_return(RUNS / multi_run, metric)
            single = single_run(single_model, w)
            single_train = single_end = single_total = None
            if single is not None:  # compared at the env steps both runs reached
                single_total = last_steps(single)
                if single_total < steps:
                    multi_train, steps = training_return(RUNS / multi_run, metric, single_total)
                single_train, single_end = training_return(single, "episode_return", steps)
            row["walkers"][w] = {
                "multi_reward": evaluated(multi_rec, w),
                "single_reward": evaluated(RESULTS / "multitask" / f"{single_model}-{w}.json", w),
                "multi_train_return": multi_train, "single_train_return": single_train,
                "at_env_steps": steps, "single_at_env_steps": single_end,
                "single_env_steps": single_total,
                "ratio": None if single_train is None else multi_train / single_train,
            }
        out[name] = row
    return out


def fmt(v: float | None, pct: bool = False) -> str:
    if v is None:
        return "-"
    return f"{v:.1%}" if pct else f"{v:,.1f}"


def markdown(table: dict) -> str:
    """The rewards table and the ratios table of docs/results.md."""
    head = "| | " + " | ".join(w[len("Walker"):] for w in WALKERS) + " | mean |"
    sep = "|---" * (len(WALKERS) + 2) + "|"
    lines = [head, sep]
    for name, row in table.items():
        multi_m = row.get("multi_steps_per_body", 0) / 1e6
        single_steps = [row["walkers"][w]["single_env_steps"] for w in WALKERS]
        single_m = f"{min(single_steps) / 1e6:.1f}M" if None not in single_steps else "-"
        for kind, label in (("single", f"{row['single_model']}, one walker each "
                                       f"({single_m} steps)"),
                            ("multi", f"{row['multi_model']}, five at once "
                                      f"({multi_m:.2f}M per walker)")):
            vals = [row["walkers"][w][f"{kind}_reward"] for w in WALKERS]
            mean = None if None in vals else float(np.mean(vals))
            lines.append(f"| {label} | " + " | ".join(fmt(v) for v in vals) + f" | {fmt(mean)} |")
        paper = PAPER[name][0]
        if paper:
            lines.append(f"| the paper's multi-task {name} | " + " | ".join(map(fmt, paper))
                         + f" | {fmt(float(np.mean(paper)))} |")
    lines += ["", head.replace("| |", "| multi / single training return |"), sep]
    for name, row in table.items():
        r = [row["walkers"][w]["ratio"] for w in WALKERS]
        steps = row["walkers"][WALKERS[0]]["at_env_steps"]
        mean = None if None in r else float(np.mean(r))
        lines.append(f"| {row['multi_model']} / {row['single_model']}, at {steps / 1e6:.2f}M "
                     "steps per walker | " + " | ".join(fmt(v, True) for v in r)
                     + f" | {fmt(mean, True)} |")
        if PAPER[name][1]:
            p = PAPER[name][1]
            lines.append(f"| the paper's {name} | " + " | ".join(fmt(v, True) for v in p)
                         + f" | {fmt(float(np.mean(p)), True)} |")
    return "\n".join(lines)


def plot(out: Path) -> None:
    """Training return per walker, each model alone and five at once: the mean over 3 seeds,
    averaged over ``LAST`` iterations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(WALKERS), figsize=(4 * len(WALKERS), 3.2))
    for ax, w in zip(axes, WALKERS, strict=True):
        drawn = set()  # a single-walker run once, where two sets share it
        for k, (multi_model, multi_run, single_model) in enumerate(sets().values()):
            for run, metric, label, style in (
                    (single_run(single_model, w), "episode_return", single_model, "-"),
                    (RUNS / multi_run, f"{w}/episode_return", f"{multi_model}, five at once",
                     "--")):
                if run is None or run in drawn or not run.exists():
                    continue
                drawn.add(run)
                seeds = list(read_metrics(run).values())
                curves = [curve(rows, metric) for rows in seeds]
                n = min(len(c[0]) for c in curves)
                with warnings.catch_warnings():  # iterations before any episode ended
                    warnings.simplefilter("ignore", RuntimeWarning)
                    y = np.nanmean(np.stack([c[1][:n] for c in curves]), axis=0)
                window = min(LAST, n)  # a run shorter than the window: one point
                y = np.convolve(np.nan_to_num(y), np.ones(window) / window, mode="valid")
                ax.plot(curves[0][0][window - 1:n] / 1e6, y, style, color=f"C{k}", label=label)
        ax.set_title(w[len("Walker"):])
        ax.set_xlabel("env steps per walker (M)")
    axes[0].set_ylabel("training episode return (fast physics)")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=80)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=RESULTS / "multitask" / "table52.json")
    p.add_argument("--plot", type=Path, help="also draw the training curves here (.png)")
    args = p.parse_args()
    if args.plot:
        plot(args.plot)
    table = build()
    args.out.write_text(json.dumps(table, indent=1))
    print(markdown(table))


if __name__ == "__main__":
    main()
