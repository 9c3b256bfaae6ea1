"""Zero-shot Centipede transfer with the normaliser laid out by position along the body.

By default (``evaluate.transfer_obs_stats``) a same-named node keeps its own statistics and a
new node gets the pooled statistics of its kind, so CentipedeSix's tail torso (``body_2``) keeps
its tail statistics where CentipedeEight puts it in the middle. Here the target's last torso and
its legs take the source's last torso's statistics, every other torso past the source's last
middle one takes the source's last middle torso's, and the rest are matched by name. Each
cell is evaluated both ways (100 ``faithful`` episodes, C MuJoCo) and written to ``--out``:

    python experiments/normaliser_by_position.py CHECKPOINT --targets CentipedeEight,CentipedeTen \
        --out record.json [--episodes 100] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import re
import time

import jax.numpy as jnp
import numpy as np

from nervenet_jax import checkpoint
from nervenet_jax import evaluate as ev
from nervenet_jax import graph as graph_lib
from nervenet_jax.ppo import RunningStats
from nervenet_jax.train import make_setup

TORSO = re.compile(r"(torso|body|bodyupdown)_(\d+)$")
LEG = re.compile(r"(lefthip|righthip|ankle)_(\d+)$")


def torso_index(name: str) -> int:
    """The torso a Centipede node belongs to (legs ``2t`` and ``2t + 1`` hang off torso ``t``)."""
    if m := TORSO.match(name):
        return int(m.group(2))
    if m := LEG.match(name):
        return int(m.group(2)) // 2
    raise ValueError(f"{name!r} is not a Centipede node (torso_k, body_k, lefthip_k, ...)")


def source_name(name: str, src_torsos: int, dst_torsos: int) -> str:
    """The source node whose statistics ``name`` takes: by position, head, middle or tail."""
    t = torso_index(name)
    if t < src_torsos - 1:
        return name
    s = src_torsos - 1 if t == dst_torsos - 1 else src_torsos - 2
    base, k = name.rsplit("_", 1)
    return f"{base}_{s if TORSO.match(name) else 2 * s + int(k) % 2}"


def stats_by_position(stats: RunningStats, src: graph_lib.AgentGraph,
                      dst: graph_lib.AgentGraph) -> RunningStats:
    """``stats`` laid out for ``dst`` by position; entries outside nodes as the default."""
    base = ev.transfer_obs_stats(stats, src, dst)
    count = lambda g: sum(1 for n in g.node_names if re.match(r"(torso|body)_\d+$", n))  # noqa: E731
    n_src, n_dst = count(src), count(dst)
    where = {n: i for i, n in enumerate(src.node_names)}
    index = -np.ones(base.mean.shape[0], np.int64)
    for j, name in enumerate(dst.node_names):
        if len(dst.node_obs[j]):
            index[dst.node_obs[j]] = src.node_obs[where[source_name(name, n_src, n_dst)]]
    take = jnp.asarray(index >= 0)
    safe = np.maximum(index, 0)
    return RunningStats(jnp.where(take, stats.mean[safe], base.mean),
                        jnp.where(take, stats.var[safe], base.var), stats.count)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint")
    p.add_argument("--targets", required=True, help="comma-separated Centipede envs")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    a = p.parse_args()
    ckpt = checkpoint.load(a.checkpoint)
    src = make_setup(ckpt.config).graph
    cells = []
    for env in a.targets.split(","):
        policy = ev.policy_for(ckpt, env, profile="faithful")
        dst = graph_lib.from_mjcf(policy.env.mj_model, policy.env.obs_spec, name=env)
        row = {"env": env}
        for layout, pol in (("by_name", policy), ("by_position", policy._replace(
                obs_stats=stats_by_position(ckpt.obs_stats, src, dst)))):
            t = time.time()
            row[layout] = dict(ev.evaluate(pol, a.episodes, seed=a.seed), eval_s=time.time() - t)
        cells.append(row)
    with open(a.out, "w") as f:
        json.dump({"checkpoint": a.checkpoint, "episodes": a.episodes, "seed": a.seed,
                   "cells": cells}, f, indent=1)


if __name__ == "__main__":
    main()
