"""Average the parameters of several checkpoints of one seed (weight averaging along a run).

The snapshots a run keeps (``--keep-snapshots``) lie along one training trajectory; their
parameters, averaged leaf by leaf, give one policy (stochastic weight averaging). The
observation statistics are those of the last checkpoint given, the optimiser state is dropped.

    python experiments/average_checkpoints.py OUT RUN/seed0/snapshots/step* [RUN/seed0]

Session 28 (docs/results.md) found the averages of SnakeThree snapshots score about their
members' mean, no more.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from nervenet_jax import checkpoint, models
from nervenet_jax.train import TrainConfig


def network_settings(config: TrainConfig) -> dict[str, Any]:
    """The settings of ``config`` that shape the network and the observations it reads."""
    same_values = {"matmul_precision", "typed_matmul", "layout", "weight_grad"}  # speed only
    keep = {"env", "model", "mlp_hidden", "normalize_observations", "obs_clip",
            *models.GNNSpec._fields} - same_values
    return {k: v for k, v in config.to_dict().items() if k in keep}


def average(cks: Sequence[checkpoint.Checkpoint]) -> Any:
    """The leaf-by-leaf mean of the checkpoints' parameters; ``ValueError`` unless they share
    one network (``network_settings``); training-only settings may differ."""
    if not cks:
        raise ValueError("give at least one checkpoint to average")
    first = network_settings(cks[0].config)
    for ck in cks[1:]:
        other = network_settings(ck.config)
        diff = sorted(k for k in first if first[k] != other[k])
        if diff:
            raise ValueError(f"checkpoints differ in {diff}: average snapshots of one run only")
    return jax.tree_util.tree_map(lambda *xs: np.mean(np.stack(xs), axis=0),
                                  *[ck.params for ck in cks])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="folder for the averaged checkpoint.npz")
    ap.add_argument("checkpoints", nargs="+", help="checkpoint folders or files, oldest first")
    args = ap.parse_args()
    cks = [checkpoint.load(p) for p in args.checkpoints]
    last = cks[-1]
    extra = {k: v for k, v in last.meta.items() if k not in ("format", "config", "graph")}
    extra["averaged"] = [str(p) for p in args.checkpoints]
    path = checkpoint.save(args.out, last.config, average(cks), last.obs_stats,
                           graph=last.meta.get("graph"), **extra)
    print(f"averaged {len(cks)} checkpoints into {path}")


if __name__ == "__main__":
    main()
