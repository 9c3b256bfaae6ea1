"""The throughput benchmark grid (as ``nervenet-jax bench``), records to
``benchmarks/results/throughput/``.

    python experiments/benchmark.py --envs CentipedeSix --models nervenet,treenet,mlp \
        --profiles fast,faithful --num-envs 256,4096,32768 --seeds 1,8
    python experiments/benchmark.py --render benchmarks/results/throughput   # table into docs/
"""

from __future__ import annotations

import argparse
import json

from nervenet_jax import bench, records


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    bench.add_bench_flags(p)
    args = p.parse_args()
    if args.render:
        n = records.render_folder(args.render, args.doc, args.plot or None)
        print(f"rendered {n} records into {args.doc}")
        return
    for rec in bench.run(bench.BenchPlan.from_args(args), out_dir=args.out):
        print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
