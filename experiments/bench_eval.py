"""Wall time of evaluating a checkpoint (compile included) on each evaluation backend.

    python experiments/bench_eval.py checkpoints/nervenet/CentipedeSix --env CentipedeForty \
        --episodes 100 --backends mujoco,mjx

Writes one JSON record per backend (``eval_<device>_<env>_<backend>.json``) with the device,
the host's CPU count, the wall time from building the policy to the last episode's end, and
the scores, to benchmarks/results/.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from nervenet_jax import bench, checkpoint, evaluate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("checkpoint")
    p.add_argument("--env", required=True)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--profile", default="faithful")
    p.add_argument("--backends", default="mujoco,mjx")
    p.add_argument("--out", default="benchmarks/results")
    p.add_argument("--note", default="", help="free text kept in each record (e.g. what else ran)")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    device = bench.device_name()
    ckpt = checkpoint.load(args.checkpoint)
    for backend in args.backends.split(","):
        t0 = time.perf_counter()
        policy = evaluate.policy_for(ckpt, args.env, None, args.profile)
        res = evaluate.evaluate(policy, args.episodes, backend=backend)
        rec = {"device": device, "cpu_count": os.cpu_count(), "checkpoint": args.checkpoint,
               "eval_s": time.perf_counter() - t0, **res,
               "peak_memory_bytes": bench.peak_memory(),
               **({"note": args.note} if args.note else {})}
        dev = bench.device_slug(device)
        (out / f"eval_{dev}_{args.env}_{backend}.json").write_text(json.dumps(rec, indent=1))
        print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
