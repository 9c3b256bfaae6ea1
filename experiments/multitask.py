"""Table 5.2: a policy trained on several bodies at once, evaluated on each of them and
zero-shot on held-out bodies, every seed; one record per folder.

    python experiments/multitask.py checkpoints/nervenet/Walkers --zero-shot WalkerKangaroo
    python experiments/multitask.py --beside CentipedeSix \
        benchmarks/results/multitask/nervenet-CentipedeFourSixEight.json

writes ``benchmarks/results/multitask/<model>-<folder name>.json``: per seed and body the mean
reward of 100 episodes (``faithful`` physics, C MuJoCo, evaluation seed 0), and the means over
seeds beside the paper's multi-task numbers. ``--beside SOURCE`` prints, for records already
written, a markdown table of each body's mean beside the single-body agents trained on
SOURCE (NerveNet and MLP-Bind, their 100-episode cells in
``benchmarks/results/zero_shot_<family>.json``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from nervenet_jax import checkpoint, evaluate

OUT = Path("benchmarks/results/multitask")
# Table 5.2's multi-task NerveNet rewards (the paper's goal for this project's runs)
PAPER = {"WalkerHalfHumanoid": 2536.5, "WalkerHopper": 2113.6, "WalkerOstrich": 1714.6,
         "WalkerWolf": 2054.5, "WalkerHorse": 2343.6}


def run_folder(folder: Path, zero_shot: list[str], episodes: int, seed: int) -> dict:
    seeds = checkpoint.load_seeds(folder)
    first = next(iter(seeds.values()))
    refused = {}
    for body in zero_shot:  # a model with layers per body drives none but its own
        try:
            evaluate.policy_for(first, body, profile="faithful")
        except ValueError as err:
            refused[body] = str(err)
            print(f"[{folder}] {body}: no zero-shot ({err})", file=sys.stderr, flush=True)
    bodies = list(first.config.env.names) + [b for b in zero_shot if b not in refused]
    rows: dict[str, dict[str, float]] = {}
    for s, ck in seeds.items():
        rows[str(s)] = {}
        for body in bodies:
            t0 = time.perf_counter()
            policy = evaluate.policy_for(ck, body, profile="faithful")
            res = evaluate.evaluate(policy, episodes, seed=seed)
            rows[str(s)][body] = res["reward_mean"]
            print(f"[{folder} seed {s}] {body}: {res['reward_mean']:.1f} "
                  f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    means = {b: float(np.mean([r[b] for r in rows.values()])) for b in bodies}
    return {"folder": str(folder), "model": first.config.network.model,
            "trained_on": list(first.config.env.names), "zero_shot": zero_shot,
            "zero_shot_refused": refused,
            "env_steps_per_body": first.meta.get("env_steps"), "episodes": episodes,
            "eval_seed": seed, "profile": "faithful", "backend": "mujoco", "seeds": rows,
            "mean": means, "paper_multitask_nervenet": PAPER}


def single_body_mean(cells: dict, column: str, source: str, target: str,
                     episodes: int = 100) -> float | None:
    """The mean over seeds of one zero-shot table cell (``None`` where none was measured)."""
    prefix = f"{column}|{source}|{target}|seed"
    vals = [c["reward_mean"] for k, c in cells.items()
            if k.startswith(prefix) and k.endswith(f"|{episodes}")]
    return float(np.mean(vals)) if vals else None


def beside(rec: dict, cells: dict, source: str,
           columns: tuple[str, ...] = ("NerveNet", "MLP-Bind")) -> str:
    """Markdown: each body of a multi-body record (mean over its seeds) beside the agents
    trained on ``source`` alone; the best of each row in bold."""
    name = "+".join(b.replace("Centipede", "") for b in rec["trained_on"])
    lines = [f"| body | {name} ({len(rec['seeds'])} seeds) | "
             + " | ".join(f"{c} {source} alone" for c in columns) + " |",
             "|" + " --- |" * (2 + len(columns))]
    for body, mean in rec["mean"].items():
        vals = [mean] + [single_body_mean(cells, c, source, body) for c in columns]
        best = max(v for v in vals if v is not None)
        text = ["-" if v is None else (f"**{v:,.1f}**" if v == best else f"{v:,.1f}")
                for v in vals]
        role = "trained on" if body in rec["trained_on"] else "zero-shot"
        lines.append(f"| {body} ({role}) | " + " | ".join(text) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folders", nargs="+", type=Path, help="folders of seed<k>/ checkpoints")
    p.add_argument("--zero-shot", default="", help="comma-separated held-out bodies")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0, help="evaluation seed")
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--label", help="the records' name before the folder's (default: each "
                   "checkpoint's model; e.g. nervenet-a4 for NerveNet by the A.4 recipe)")
    p.add_argument("--beside", default="", metavar="SOURCE",
                   help="print the records given as FOLDERS beside SOURCE's single-body agents")
    args = p.parse_args()
    if args.beside:
        family = "snake" if args.beside.startswith("Snake") else "centipede"
        cells = json.loads(Path(f"benchmarks/results/zero_shot_{family}.json").read_text())
        for path in args.folders:
            print(beside(json.loads(path.read_text()), cells["cells"], args.beside))
        return
    args.out.mkdir(parents=True, exist_ok=True)
    held_out = [x for x in args.zero_shot.split(",") if x]
    for folder in args.folders:
        rec = run_folder(folder, held_out, args.episodes, args.seed)
        name = f"{args.label or rec['model']}-{folder.name}.json"
        (args.out / name).write_text(json.dumps(rec, indent=1))
        print(json.dumps(rec["mean"]))


if __name__ == "__main__":
    main()
