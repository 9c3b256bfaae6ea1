"""Table 5.3: the robustness sweep (``nervenet-jax robustness``) of every seed of shipped or
trained agents, one record per folder.

    python experiments/robustness.py checkpoints/nervenet/CentipedeSix checkpoints/mlp/CentipedeSix

writes ``benchmarks/results/robustness/<set>-<Env>.json`` (``<set>``: the folder above,
``nervenet``, ``mlp``, ``nervenet-undirected`` ...; ``<model>-randomized`` for agents trained
under ``--randomize``, wherever their folder lies): per seed the base reward and the
perturbed / base ratios of the paper's sweep (mass x0.95 .. 0.75, strength x1.25 .. 2.25), 100
episodes each under ``faithful`` physics with C MuJoCo, and the means over seeds. Other sweeps:

    python experiments/robustness.py checkpoints/nervenet/CentipedeSix \
        --factors "limb=0.8,0.9,1.1,1.2" --tag limb     # -> <set>-<Env>-limb.json
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from nervenet_jax import checkpoint
from nervenet_jax.robustness import PAPER_FACTORS, parse_factors, sweep

OUT = Path("benchmarks/results/robustness")


def sweep_seed(folder: Path, s: int, episodes: int, seed: int, env: str | None,
               factors: dict[str, tuple[float, ...]]) -> dict:
    """One seed of ``folder`` through the sweep, with its time (a worker process's job)."""
    t0 = time.perf_counter()
    row = sweep(checkpoint.load_seeds(folder, [s])[s], env, factors, episodes, seed,
                progress=lambda line: print(f"[{folder} seed {s}] {line}", file=sys.stderr,
                                            flush=True))
    row["seconds"] = time.perf_counter() - t0
    return row


def run_folder(folder: Path, episodes: int, seed: int, env: str | None,
               factors: dict[str, tuple[float, ...]] = PAPER_FACTORS, workers: int = 1) -> dict:
    """Every seed of ``folder`` through the sweep (default the paper's), ``workers`` seeds at
    a time in their own processes; means over seeds."""
    seeds = checkpoint.load_seeds(folder)
    if workers > 1:
        ctx = multiprocessing.get_context("spawn")  # no fork of a process that holds JAX
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            futures = {s: pool.submit(sweep_seed, folder, s, episodes, seed, env, factors)
                       for s in seeds}
            rows = {str(s): f.result() for s, f in futures.items()}
    else:
        rows = {str(s): sweep_seed(folder, s, episodes, seed, env, factors) for s in seeds}
    first = next(iter(seeds.values()))
    out = {"folder": str(folder), "env": env or first.config.env.name,
           "model": first.config.network.model, "episodes": episodes, "eval_seed": seed,
           "profile": "faithful", "backend": "mujoco", "factors": factors,
           "randomize": first.config.env.randomize, "seeds": rows}
    for key in [f"{name}_mean" for name in factors] + ["base_reward"]:
        out[key] = float(np.mean([r[key] for r in rows.values()]))
    for name in factors:
        out[name] = [float(np.mean([r[name][i] for r in rows.values()]))
                     for i in range(len(factors[name]))]
    return out


def record_name(folder: Path, env: str, randomize: str, tag: str = "") -> str:
    """``<set>-<Env>[-<tag>].json``, the set being the folder above (checkpoints/<set>/<Env>);
    agents trained under ``--randomize`` are the set ``<model>-randomized`` wherever their
    folder lies (a device's runs/<model>/<Env> too)."""
    group = folder.parent.name
    if randomize and not group.endswith("-randomized"):
        group += "-randomized"
    return f"{group}-{env}{'-' + tag if tag else ''}.json"


def check_folders(folders: list[Path], env: str | None) -> str | None:
    """What would stop the sweep of one of ``folders`` part way (a folder without seed
    checkpoints, a checkpoint of several bodies without ``--env``), checked before any sweep
    starts; None when every folder can be swept."""
    for folder in folders:
        files = checkpoint.seed_files(folder)
        if not files:
            return f"{folder} holds no seed<k>/{checkpoint.FILENAME}"
        if env is None:
            names = checkpoint.load(files[min(files)].parent).config.env.names
            if len(names) > 1:
                return (f"{folder} drives {len(names)} bodies ({', '.join(names)}): sweep it "
                        "alone with --env NAME, or leave it out of the list")
    return None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folders", nargs="+", type=Path, help="folders of seed<k>/ checkpoints")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0, help="evaluation seed")
    p.add_argument("--env", help="body to sweep (default: each checkpoint's own)")
    p.add_argument("--factors", help="another sweep, as the robustness command's --factors")
    p.add_argument("--tag", default="", help="record name suffix (<set>-<Env>-<tag>.json)")
    p.add_argument("--workers", type=int, default=1,
                   help="seeds swept at once, each in its own process")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    factors = parse_factors(args.factors) if args.factors else PAPER_FACTORS
    problem = check_folders(args.folders, args.env)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        raise SystemExit(2)
    args.out.mkdir(parents=True, exist_ok=True)
    for folder in args.folders:
        rec = run_folder(folder, args.episodes, args.seed, args.env, factors, args.workers)
        name = record_name(folder, rec["env"], rec["randomize"], args.tag)
        (args.out / name).write_text(json.dumps(rec, indent=1))
        means = ", ".join(f"{k} {rec[k + '_mean']:.1%}" for k in factors)
        print(f"{folder}: base {rec['base_reward']:.1f}, {means} "
              f"(mean of {len(rec['seeds'])} seeds)")


if __name__ == "__main__":
    main()
