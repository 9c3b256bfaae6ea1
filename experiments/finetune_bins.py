"""Fine-tuning curves as the binned table of docs/results.md.

Usage:
    python experiments/finetune_bins.py RECORD_OR_RUN [RECORD_OR_RUN ...] [--bin 5e4] [--steps 2e5]
    e.g. benchmarks/results/finetune/centipede_6_to_10_nervenet_legs_3seeds.json (a transfer record)
    and benchmarks/results/finetune/centipede_6_to_10_treenet_scratch (a run folder)

Each argument is a ``transfer.json`` record (``nervenet-jax transfer --finetune-steps``; its
fine-tuning curves, one per seed, and its from-scratch curve when it has one) or a run folder
of ``nervenet-jax train`` (``seed*/metrics.jsonl``). For every curve it prints the first, last
and best training return and the mean return in each bin of env steps, per seed and as the
mean over seeds, one Markdown row each. An iteration in which no episode ended carries the
previous return forward, as ``nervenet-jax plot`` draws it.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from nervenet_jax.config import TrainConfig
from nervenet_jax.plotting import curve, read_metrics


def carried(points: list) -> tuple[np.ndarray, np.ndarray]:
    """(steps, return) of one ``transfer.json`` curve, gaps (None) carried forward by
    ``plotting.curve``, as the plot draws them."""
    return curve([{"env_steps": x, "episode_return": y} for x, y in points], "episode_return")


def bins(x: np.ndarray, y: np.ndarray, width: float, total: float) -> list[float]:
    """Mean of ``y`` over the iterations whose step count falls in each ``width`` bin."""
    out = []
    for lo in np.arange(0.0, total, width):
        sel = (x >= lo) & (x < lo + width) & np.isfinite(y)
        out.append(float(y[sel].mean()) if sel.any() else math.nan)
    return out


def record_curves(path: Path) -> list[tuple[str, list[tuple[str, np.ndarray, np.ndarray]]]]:
    """(label, [(seed, steps, return), ...]) for each curve family in one record or run."""
    if path.is_dir():
        config_file = path / "config.json"
        config = json.loads(config_file.read_text()) if config_file.is_file() else {}
        config = config.get("config", config)
        flat = TrainConfig.from_dict(config).flat() if config else {}
        label = (f"{flat.get('model', '?')} from scratch on {flat.get('env', '?')} "
                 f"({path.name})")
        seeds = read_metrics(path)
        return [(label, [(s, *curve(rows, "episode_return")) for s, rows in seeds.items()])]
    record = json.loads(path.read_text())
    out = []
    for row in record["rows"]:
        ft = row.get("finetune")
        if not ft:
            continue
        for prefix, kind in (("", "fine-tuned"), ("scratch_", "from scratch")):
            if f"{prefix}curve" not in ft:
                continue
            curves = ft.get(f"{prefix}curves") or [ft[f"{prefix}curve"]]
            seeds = ft.get(f"{prefix}seeds") or record.get("seeds") or ["?"]
            label = f"{row['scheme']} {kind} on {row['target']} ({path.name})"
            out.append((label, [(f"seed{s}", *carried(c)) for s, c in zip(seeds, curves)]))
    return out


def fmt(values: list[float]) -> str:
    return " / ".join("nan" if math.isnan(v) else f"{v:.0f}" for v in values)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("records", nargs="+", type=Path)
    parser.add_argument("--bin", type=float, default=50_000, help="bin width in env steps")
    parser.add_argument("--steps", type=float, default=200_000, help="steps covered by the bins")
    args = parser.parse_args()
    print("| curve | seed | first / last / best | mean return per bin |")
    print("|---|---|---|---|")
    for path in args.records:
        for label, seeds in record_curves(path):
            per_seed = []
            for seed, x, y in seeds:
                b = bins(x, y, args.bin, args.steps)
                per_seed.append(b)
                finite = y[np.isfinite(y)]
                ends = [finite[0], finite[-1], finite.max()] if finite.size else [math.nan] * 3
                print(f"| {label} | {seed} | {fmt(ends)} | {fmt(b)} |")
            if len(per_seed) > 1:
                mean = fmt(list(np.mean(per_seed, 0)))
                print(f"| {label} | mean of {len(per_seed)} | | {mean} |")


if __name__ == "__main__":
    main()
