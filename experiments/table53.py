"""Table 5.3's walker rows: the robustness records of the single-walker agents beside the paper.

    python experiments/robustness.py --workers 2 \
        checkpoints/{nervenet,mlp}/Walker{HalfHumanoid,Hopper,Ostrich,Wolf,Horse}
    python experiments/table53.py     # the table; writes benchmarks/results/robustness/table53.json

Agents trained under ``--randomize`` (``checkpoints/<model>-randomized/Walker<Name>``, swept the
same way) get rows of their own where their records exist. Each cell is the mean over the
record's seeds of the perturbed / unperturbed reward, averaged over the sweep's five factors
(mass x0.95 .. 0.75, strength x1.25 .. 2.25), as the paper's.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

RECORDS = Path("benchmarks/results/robustness")
WALKERS = ("WalkerHalfHumanoid", "WalkerHopper", "WalkerWolf", "WalkerOstrich", "WalkerHorse")
MODELS = {"NerveNet": "nervenet", "MLP": "mlp"}
# trained under --randomize: rows only where records exist; the paper has none
RANDOMIZED = {"NerveNet, randomised": "nervenet-randomized", "MLP, randomised": "mlp-randomized"}
# the paper's Table 5.3, in WALKERS' order
PAPER = {
    ("NerveNet", "mass"): (0.959, 0.932, 0.901, 0.802, 0.692),
    ("MLP", "mass"): (0.333, 0.740, 0.947, 0.592, 0.406),
    ("NerveNet", "strength"): (0.311, 0.422, 0.428, 0.314, 0.365),
    ("MLP", "strength"): (0.260, 0.218, 0.273, 0.301, 0.198),
}


def build() -> dict:
    """Per model and sweep: each walker's mean ratio, the base rewards, and the episodes."""
    out: dict = {}
    found = {name: model for name, model in RANDOMIZED.items()
             if any((RECORDS / f"{model}-{w}.json").exists() for w in WALKERS)}
    for name, model in {**MODELS, **found}.items():
        for sweep in ("mass", "strength"):
            cells, base, episodes = {}, {}, set()
            for w in WALKERS:
                path = RECORDS / f"{model}-{w}.json"
                if path.exists():
                    rec = json.loads(path.read_text())
                    cells[w] = rec[f"{sweep}_mean"]
                    base[w] = rec["base_reward"]
                    episodes.add(rec["episodes"])
            out[f"{name}/{sweep}"] = {"walkers": cells, "base_reward": base,
                                      "episodes": sorted(episodes),
                                      "mean": float(np.mean(list(cells.values())))
                                      if len(cells) == len(WALKERS) else None,
                                      "paper": dict(zip(WALKERS, PAPER[(name, sweep)],
                                                        strict=True))
                                      if (name, sweep) in PAPER else None}
    return out


def markdown(table: dict) -> str:
    """Rows per model and sweep, this project's and the paper's."""
    pct = lambda v: "-" if v is None else f"{v:.1%}"  # noqa: E731
    lines = ["| | " + " | ".join(w[len("Walker"):] for w in WALKERS) + " | mean |",
             "|---" * (len(WALKERS) + 2) + "|"]
    for key, row in table.items():
        vals = [row["walkers"].get(w) for w in WALKERS]
        lines.append(f"| {key} | " + " | ".join(pct(v) for v in vals) + f" | {pct(row['mean'])} |")
        if row["paper"] is None:
            continue
        paper = list(row["paper"].values())
        lines.append(f"| {key}, the paper | " + " | ".join(pct(v) for v in paper)
                     + f" | {pct(float(np.mean(paper)))} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=RECORDS / "table53.json")
    args = p.parse_args()
    table = build()
    args.out.write_text(json.dumps(table, indent=1))
    print(markdown(table))


if __name__ == "__main__":
    main()
