"""Does JAX's persistent compilation cache save the training program's compile?

    python experiments/compile_cache.py --env SnakeThree --num-envs 16

Each case runs twice, each time in a fresh process sharing one empty cache folder: the
training program jitted from ``make_train(config)`` without a metrics callback (plain), the same
with a callback (as ``nervenet-jax train --iterations-per-call 0`` builds it), and
``runner.run_training`` in calls of 2 iterations that return their metrics (calls, as
``nervenet-jax train`` runs by default). It times the first call (compile and run), counts the
cache entries written, and writes one JSON record (with the device name) to
benchmarks/results/compile_cache/. JAX does not store programs that contain host callbacks.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = """
import json, sys, time
import jax
from nervenet_jax.train import TrainConfig, make_train
cfg = TrainConfig(env=sys.argv[1], num_envs=int(sys.argv[2]), unroll_length=16,
                  total_steps=int(sys.argv[2]) * 16 * 4)
callback = (lambda run, it, metrics: None) if sys.argv[3] == "callback" else None
start = time.perf_counter()
if sys.argv[3] == "calls":
    from nervenet_jax.runner import run_training
    compile_s = run_training(cfg, (0,), None, iterations_per_call=2)["compile_s"]
    print(json.dumps({"first_call_s": time.perf_counter() - start, "compile_s": compile_s}))
else:
    jax.block_until_ready(jax.jit(make_train(cfg, callback))(jax.random.PRNGKey(0)))
    print(json.dumps({"first_call_s": time.perf_counter() - start}))
"""


def _entries(folder: Path) -> int:
    """Cache entries (files) under ``folder``, autotuning caches included."""
    return sum(1 for p in folder.rglob("*") if p.is_file())


def probe(env: str, num_envs: int, case: str, cache: Path) -> list[dict]:
    """Two fresh processes of ``case`` ('plain', 'callback' or 'calls') sharing the cache
    folder."""
    runs = []
    for attempt in (1, 2):
        before = _entries(cache)
        done = subprocess.run([sys.executable, "-c", CHILD, env, str(num_envs), case],
                              capture_output=True, text=True, check=True,
                              env=dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(cache)))
        result = json.loads(done.stdout.strip().splitlines()[-1])
        runs.append({"attempt": attempt, **result, "entries_written": _entries(cache) - before})
    return runs


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--env", default="SnakeThree")
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--out", default="benchmarks/results/compile_cache")
    args = p.parse_args()
    from nervenet_jax import bench

    record = {"device": bench.device_name(), "env": args.env, "num_envs": args.num_envs,
              "unroll_length": 16, "iterations": 4, "cases": {}}
    for case in ("plain", "callback", "calls"):
        with tempfile.TemporaryDirectory() as cache:
            record["cases"][case] = probe(args.env, args.num_envs, case, Path(cache))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{bench.device_slug(record['device'])}_{args.env}_n{args.num_envs}.json"
    path.write_text(json.dumps(record, indent=1) + "\n")
    for case, runs in record["cases"].items():
        print(case, " / ".join(f"{r['first_call_s']:.1f} s ({r['entries_written']} entries)"
                               for r in runs))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
