"""Pictures: agent graphs (like the paper's appendix B) and learning curves over seeds."""

from __future__ import annotations

import gzip
import json
import math
import warnings
from collections import deque
from pathlib import Path

import numpy as np

from nervenet_jax.graph import AgentGraph

TYPE_COLOURS = {"root": "#d62728", "joint": "#1f77b4", "body": "#2ca02c"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, out: str | Path) -> Path:
    """Write ``fig`` to the PNG ``out`` (making its folder) and close it."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def graph_layout(g: AgentGraph) -> np.ndarray:
    """Tree layout: x by hop distance from node 0, y spreading the nodes of each level."""
    adj: dict[int, list[int]] = {i: [] for i in range(g.num_nodes)}
    for s, r in g.edges:
        adj[int(s)].append(int(r))
    start = g.num_nodes - 1 if g.star else 0
    depth = {start: 0}
    queue = deque([start])
    while queue:
        n = queue.popleft()
        for m in adj[n]:
            if m not in depth:
                depth[m] = depth[n] + 1
                queue.append(m)
    levels: dict[int, list[int]] = {}
    for n in range(g.num_nodes):
        levels.setdefault(depth.get(n, 0), []).append(n)
    pos = np.zeros((g.num_nodes, 2))
    for d, nodes in levels.items():
        for k, n in enumerate(nodes):
            pos[n] = (d, (len(nodes) - 1) / 2.0 - k)
    return pos


def plot_graph(g: AgentGraph, out: str | Path) -> Path:
    """Draw ``g`` (nodes coloured by type, labelled by name) into a PNG."""
    plt = _pyplot()
    pos = graph_layout(g)
    height = max(3.0, 0.45 * max(np.ptp(pos[:, 1]) + 1, 1))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.8 * (pos[:, 0].max() + 1)), height))
    for s, r in g.edges:
        if s < r:
            ax.plot(*pos[[s, r]].T, color="#999999", lw=1, zorder=1)
    for t, colour in TYPE_COLOURS.items():
        idx = [i for i, nt in enumerate(g.node_types) if nt == t]
        if idx:
            ax.scatter(pos[idx, 0], pos[idx, 1], s=260, color=colour, label=t, zorder=2)
    actuated = set(int(n) for n in g.actuated_nodes)
    for i, name in enumerate(g.node_names):
        ax.annotate(name + ("" if i in actuated or g.node_types[i] != "joint" else " (passive)"),
                    pos[i], xytext=(6, 6), textcoords="offset points", fontsize=7)
    ax.set_title(f"{g.name}: {g.num_nodes} nodes, {g.num_edges // 2} edges")
    ax.legend(loc="best", fontsize=8)
    ax.axis("off")
    return _save(plt, fig, out)


def read_metrics(run: str | Path) -> dict[str, list[dict]]:
    """Per-seed metric records of a run directory (``seed*/metrics.jsonl``, or the same
    gzipped, ``metrics.jsonl.gz``, as the committed records keep them)."""
    run = Path(run)
    files = []
    for name in ("metrics.jsonl", "metrics.jsonl.gz"):
        files = sorted(run.glob(f"seed*/{name}")) or sorted(run.glob(name))
        if files:
            break
    if not files:
        raise ValueError(f"no metrics found in {run} (expected seed*/metrics.jsonl, as written "
                         "by 'nervenet-jax train', or metrics.jsonl.gz)")
    out = {}
    for f in files:
        text = gzip.decompress(f.read_bytes()).decode() if f.suffix == ".gz" else f.read_text()
        rows = [json.loads(line) for line in text.splitlines() if line.strip()]
        out[f.parent.name if f.parent != run else "seed0"] = rows
    return out


def curve(rows: list[dict], metric: str, x: str = "env_steps") -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of one seed, with iterations where the metric is undefined carried forward."""
    xs, ys, last = [], [], math.nan
    for row in rows:
        v = row.get(metric, math.nan)
        if v is not None and not (isinstance(v, float) and math.isnan(v)):
            last = float(v)
        xs.append(float(row[x]))
        ys.append(last)
    return np.array(xs), np.array(ys)


def _draw_runs(ax, runs: list[str | Path], metric: str,
               labels: list[str] | None = None, dashed: bool = False,
               colour: str | None = None) -> None:
    """Each run's mean over its seeds, with a band of one std."""
    for k, run in enumerate(runs):
        seeds = read_metrics(run)
        curves = [curve(rows, metric) for rows in seeds.values()]
        n = min(len(c[0]) for c in curves)
        x = curves[0][0][:n]
        ys = np.stack([c[1][:n] for c in curves])
        with warnings.catch_warnings():  # iterations before any episode ended are all-NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            mean, std = np.nanmean(ys, axis=0), np.nanstd(ys, axis=0)
        label = labels[k] if labels else f"{Path(run).name} ({len(curves)} seeds)"
        line, = ax.plot(x, mean, label=label, ls="--" if dashed else "-", color=colour)
        ax.fill_between(x, mean - std, mean + std, alpha=0.25, color=line.get_color(), lw=0)


def run_bodies(run: str | Path) -> list[str]:
    """The bodies a run folder trained on (its ``config.json``; [] when it has none)."""
    file = Path(run) / "config.json"
    if not file.is_file():
        return []
    env = json.loads(file.read_text()).get("config", {}).get("env", {})
    return [x.strip() for x in str(env.get("name", "")).split(",") if x.strip()]


def plot_runs(runs: list[str | Path], out: str | Path, metric: str = "episode_return",
              labels: list[str] | None = None) -> Path:
    """Learning curves: for each run, the mean over its seeds and a band of one std; a run of
    several bodies draws one curve per body (``<body>/<metric>``)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, run in enumerate(runs):
        bodies = run_bodies(run)
        label = labels[k] if labels else None
        if len(bodies) > 1:
            for body in bodies:
                _draw_runs(ax, [run], f"{body}/{metric}",
                           [f"{label + ': ' if label else ''}{body}"])
        else:
            _draw_runs(ax, [run], metric, [label] if label else None)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(metric.replace("_", " "))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(plt, fig, out)


def plot_table(values: np.ndarray, rows: list[str], cols: list[str], out: str | Path,
               title: str = "", fmt: str = "{:.0f}") -> Path:
    """A heat map of a table (rows x cols), each cell annotated; NaN cells left blank."""
    plt = _pyplot()
    values = np.asarray(values, float)
    fig, ax = plt.subplots(figsize=(1.3 * len(cols) + 2.5, 0.45 * len(rows) + 1.5))
    masked = np.ma.masked_invalid(values)
    im = ax.imshow(masked, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(cols)), cols)
    ax.set_yticks(range(len(rows)), rows)
    finite = values[np.isfinite(values)]
    mid = (finite.max() + finite.min()) / 2 if finite.size else 0.0
    for i in range(len(rows)):
        for j in range(len(cols)):
            if np.isfinite(values[i, j]):
                ax.text(j, i, fmt.format(values[i, j]), ha="center", va="center", fontsize=8,
                        color="black" if values[i, j] > mid else "white")
    ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, fraction=0.04)
    return _save(plt, fig, out)


def finetune_series(table: dict) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
    """Fine-tuning curves of a ``transfer.json`` table: label -> (env steps, episode return,
    per-seed returns (seeds x steps, NaN where a seed has none yet) or None for one seed)."""
    series = {}
    for row in table["rows"]:
        ft = row.get("finetune")
        if not ft:
            continue
        for key, kind in (("curve", "pre-trained"), ("scratch_curve", "from scratch")):
            keep = [i for i, (_, y) in enumerate(ft.get(key, [])) if y is not None]
            if not keep:
                continue
            xs = np.array([ft[key][i][0] for i in keep], float)
            ys = np.array([ft[key][i][1] for i in keep], float)
            per_seed = ft.get(key + "s") or []
            band = None
            if len(per_seed) > 1:
                band = np.array([[np.nan if c[i][1] is None else c[i][1] for i in keep]
                                 for c in per_seed], float)
            n = len(per_seed) if len(per_seed) > 1 else 1
            label = (f"{table['source']} -> {row['target']} {row['scheme']}, {kind}"
                     + (f" ({n} seeds)" if n > 1 else ""))
            series[label] = (xs, ys, band)
    return series


def _draw_finetune(ax, tables: list[str | Path], colours: dict[str, str]) -> int:
    """The fine-tuning curves of ``transfer.json`` files (or folders); returns how many.

    ``colours`` (pair and model -> colour) is filled in as new pairs come.
    """
    n = 0
    for path in tables:
        path = Path(path)
        table = json.loads((path / "transfer.json" if path.is_dir() else path).read_text())
        for label, (x, y, band) in finetune_series(table).items():
            # one colour per model and pair; the from-scratch baseline dashed in the same colour
            pair = label.rsplit(", ", 1)[0]
            colour = colours.setdefault(pair, f"C{len(colours) % 10}")
            colours.setdefault(f"model:{table.get('model')}", colour)
            ax.plot(x, y, ls="--" if "scratch" in label else "-", color=colour, label=label)
            if band is not None:  # the spread of the seeds around their mean
                with np.errstate(all="ignore"):
                    ax.fill_between(x, np.nanmin(band, 0), np.nanmax(band, 0), color=colour,
                                    alpha=0.15, lw=0)
            n += 1
    return n


def _run_config(run: str | Path) -> dict | None:
    """A run folder's ``config.json`` settings by flag name, or None where it has none."""
    path = Path(run) / "config.json"
    if not path.is_file():
        return None
    from nervenet_jax.config import TrainConfig

    data = json.loads(path.read_text())
    return TrainConfig.from_dict(data.get("config", data)).flat()


def run_style(run: str | Path, colours: dict[str, str]) -> tuple[str, str, bool]:
    """(colour, label, dashed) of a run folder drawn beside fine-tuning tables.

    A folder whose name says ``scratch`` is dashed. Its colour is that of its model's table
    (``colours`` holds ``model:<name>`` keys from ``_draw_finetune``), else that of the folder
    named the same without ``scratch``; new keys are added to ``colours``. The label names the
    run's env and model where its ``config.json`` says them.
    """
    name = Path(run).name
    scratch = "scratch" in name
    config = _run_config(run)
    model_key = f"model:{config['model']}" if config else ""
    key = model_key if model_key in colours else name.replace("_scratch", "").replace(
        "scratch_", "")
    colour = colours.setdefault(key, f"C{len(colours) % 10}")
    n = len(read_metrics(run))
    seeds = f"({n} seed{'s' * (n > 1)})"
    label = (f"{config['env']} {config['model']}, {'from scratch' if scratch else 'trained'} "
             f"{seeds}" if config else f"{name} {seeds}")
    return colour, label, scratch


def plot_finetune(tables: list[str | Path], out: str | Path,
                  runs: list[str | Path] = ()) -> Path:
    """Fine-tuned against from-scratch learning curves of ``transfer.json`` files (or folders).

    ``runs``: training run folders (``seed*/metrics.jsonl``, e.g. a fine-tuning run's or a
    from-scratch ``nervenet-jax train`` run's) drawn on the same axes, mean and one std over
    their seeds; a folder whose name says ``scratch`` is dashed, in the colour of the folder
    named the same without it.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    colours: dict[str, str] = {}
    n = _draw_finetune(ax, tables, colours)
    for run in runs:
        colour, label, dashed = run_style(run, colours)
        _draw_runs(ax, [run], "episode_return", labels=[label], dashed=dashed, colour=colour)
    if not n and not runs:
        raise ValueError("no fine-tuning curves in these tables: run 'nervenet-jax transfer' "
                         "with --finetune-steps N (and --scratch for the baseline)")
    ax.set_xlabel("environment steps on the target")
    ax.set_ylabel("episode return (training)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(plt, fig, out)


def plot_throughput(series: dict[str, tuple[list[int], list[float]]], out: str | Path) -> Path:
    """Env steps/s against batch size (log-log), one line per ``bench.throughput_series`` key.

    Raw-stepping lines are dashed, training lines solid.
    """
    if not series:
        raise ValueError("no throughput records to plot: run 'nervenet-jax bench' first")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 5))
    colours = plt.get_cmap("tab20")
    for i, (label, (n, steps)) in enumerate(sorted(series.items())):
        ax.plot(n, steps, marker="os^v"[i // 20 % 4], ls="--" if "raw stepping" in label else "-",
                color=colours(i % 20), label=label)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("num_envs (per seed)")
    ax.set_ylabel("env steps/s (all seeds)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return _save(plt, fig, out)
