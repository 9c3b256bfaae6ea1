"""Pick each seed's checkpoint of a run on its own body alone (no target body is looked at).

The candidates of every ``seed*`` folder are its final checkpoint and its kept snapshots
(``snapshots/step*``, written by runs with ``keep_snapshots``) from ``--from-step`` on. Each is
evaluated with ``nervenet-jax evaluate DIR --env ENV --episodes N --seed S --json`` under
``faithful`` physics (C MuJoCo), and the best-scoring one per seed is picked. The default
evaluation seed, 1, differs from the tables' 0, so the pick does not favour the cells that
``experiments/zero_shot.py --pretrained`` reports afterwards.

    python experiments/pick_checkpoints.py RUN --env CentipedeSix --out picks.json \
        [--episodes 50] [--seed 1] [--from-step 2e6] [--parallel 2]
"""

from __future__ import annotations

import argparse
import json
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path


def candidates(run: Path, from_step: int) -> dict[str, list[Path]]:
    """Per seed folder of ``run``: its final checkpoint and its snapshots from ``from_step``."""
    found = {}
    for seed in sorted(run.glob("seed*")):
        snaps = [s for s in sorted((seed / "snapshots").glob("step*"))
                 if int(s.name[len("step"):]) >= from_step]
        found[seed.name] = [seed, *snaps]
    if not found:
        raise ValueError(f"{run} holds no seed* folders: pass a run folder of nervenet-jax train")
    return found


def pick(scores: dict[str, dict[str, float]], cands: dict[str, list[Path]]) -> dict[str, str]:
    """Per seed, the candidate with the highest ``reward_mean`` in ``scores`` (keyed by path)."""
    return {seed: max((str(p) for p in paths), key=lambda d: scores[d]["reward_mean"])
            for seed, paths in cands.items()}


def evaluate(path: str, env: str, episodes: int, seed: int) -> dict[str, float]:
    """One ``nervenet-jax evaluate --json`` run in its own process."""
    cmd = ["nervenet-jax", "evaluate", path, "--env", env, "--episodes", str(episodes),
           "--seed", str(seed), "--json"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path)
    p.add_argument("--env", required=True, help="the body the run was trained on")
    p.add_argument("--out", type=Path, required=True, help="JSON record of every evaluation")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=1, help="evaluation seed (the tables use 0)")
    p.add_argument("--from-step", type=float, default=2e6)
    p.add_argument("--parallel", type=int, default=2, help="evaluations side by side")
    args = p.parse_args(argv)
    cands = candidates(args.run, int(args.from_step))
    paths = [str(c) for paths in cands.values() for c in paths]
    with ThreadPoolExecutor(args.parallel) as pool:
        results = pool.map(lambda d: evaluate(d, args.env, args.episodes, args.seed), paths)
        scores = dict(zip(paths, results, strict=True))
    picked = pick(scores, cands)
    how = (f"nervenet-jax evaluate <dir> --env {args.env} --episodes {args.episodes} "
           f"--seed {args.seed} --json (faithful, C MuJoCo)")
    args.out.write_text(json.dumps({"how": how, "picked": picked, "evaluations": scores},
                                   indent=1))
    for d, r in scores.items():
        print(f"{d}: {r['reward_mean']:.1f}{'  <- picked' if d in picked.values() else ''}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
