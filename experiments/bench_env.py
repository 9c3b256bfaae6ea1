"""Raw env stepping under random actions: several batch sizes, agents and batch modes.

    python experiments/bench_env.py --envs CentipedeFour,CentipedeSix --num-envs 8,64 \
        --modes vmap,map --steps 32

Writes one JSON record per configuration (with the device name) to benchmarks/results/.
On CPU, vmap over deep kinematic trees collapses; compare --modes vmap,map there.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from nervenet_jax import bench


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--envs", default="CentipedeFour,CentipedeSix,SnakeThree")
    p.add_argument("--num-envs", default="8,64")
    p.add_argument("--profiles", default="faithful")
    p.add_argument("--modes", default="vmap,map")
    p.add_argument("--steps", type=int, default=32)
    p.add_argument("--out", default="benchmarks/results")
    p.add_argument("--note", default="", help="free text kept in each record (e.g. what else ran)")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    device = bench.device_name()
    for env in args.envs.split(","):
        for profile in args.profiles.split(","):
            for n in (int(x) for x in args.num_envs.split(",")):
                for mode in args.modes.split(","):
                    rec = {"device": device, "env": env, "profile": profile, "num_envs": n,
                           "steps": args.steps, **({"note": args.note} if args.note else {}),
                           **bench.raw_stepping(env, profile, n, args.steps, mode)}
                    dev = bench.device_slug(device)
                    path = out / f"env_{dev}_{env}_{profile}_n{n}_{mode}.json"
                    path.write_text(json.dumps(rec, indent=1))
                    print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
