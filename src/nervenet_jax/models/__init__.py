"""Actor-critics over agent graphs: ``make_network(model, graph, net, perf)``.

``nervenet.py`` is the paper's network written out once; ``treenet.py`` and ``mlp.py`` the
baselines; ``kernels.py`` the faster computations of the same node states that ``perf`` picks.
"""

from __future__ import annotations

import jax

from nervenet_jax.graph import PaddedGraph
from nervenet_jax.models import kernels
from nervenet_jax.models.kernels import (
    LAYOUTS,
    MATMUL_PRECISIONS,
    MESSAGE_PASSING,
    PROP_LOOPS,
    TYPED_MATMULS,
    WEIGHT_GRADS,
)
from nervenet_jax.models.layers import Network, Params
from nervenet_jax.models.mlp import make_mlp, make_random
from nervenet_jax.models.nervenet import directed, gnn_states, make_nervenet
from nervenet_jax.models.transfer import TRANSFER_MODES, pad_params, transfer_params
from nervenet_jax.models.treenet import make_treenet

MODELS = ("nervenet", "treenet", "mlp", "random")
VALUE_MODES = ("mlp", "gnn", "shared")  # NerveNet-MLP, NerveNet-2, NerveNet-1
AGGREGATIONS = ("mean", "sum", "max")
UPDATES = ("gru", "mlp")
OUTPUT_MODES = ("shared", "per_kind")
EDGE_DIRECTIONS = ("undirected", "directed", "tied")

__all__ = ["AGGREGATIONS", "EDGE_DIRECTIONS", "LAYOUTS", "MATMUL_PRECISIONS", "MESSAGE_PASSING",
           "MODELS", "OUTPUT_MODES", "PROP_LOOPS", "TRANSFER_MODES", "TYPED_MATMULS", "UPDATES",
           "VALUE_MODES", "WEIGHT_GRADS", "Network", "Params", "make_network", "pad_params",
           "transfer_params"]


def make_network(model: str, graph: PaddedGraph, net, perf=None) -> Network:
    """The actor-critic ``model`` (one of ``MODELS``) over one padded ``graph``.

    ``net`` is a ``config.NetworkConfig`` (what the network is); ``perf`` a
    ``config.PerfConfig`` (how fast it is computed; None: the reference path of
    ``models/nervenet.py``, in float32).
    """
    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}; choose one of {list(MODELS)}")
    if graph.node_mask.ndim != 1:
        raise ValueError("make_network takes one (unbatched) PaddedGraph; use graph.index(i)")
    matmul = kernels.matmul_for("dot" if perf is None else perf.weight_grad)
    core = gnn_states if perf is None else kernels.make_core(perf)
    if model == "random":
        return make_random(graph)
    if model == "mlp":
        network = make_mlp(graph, tuple(net.mlp_hidden), matmul)
    else:
        if net.hidden <= net.kind_embed:
            raise ValueError(f"hidden ({net.hidden}) must exceed kind_embed ({net.kind_embed})")
        graph.message_up(directed(net))  # raises now on a directed kind the graph lacks
        make = make_treenet if model == "treenet" else make_nervenet
        network = make(graph, net, core, matmul)
    precision = kernels.precision_of(perf.matmul_precision if perf is not None else "float32")

    def apply(params: Params, obs: jax.Array):
        with jax.default_matmul_precision(precision):
            return network.apply(params, obs)

    return network._replace(apply=apply)
