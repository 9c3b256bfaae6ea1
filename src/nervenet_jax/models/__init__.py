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
from nervenet_jax.models.mlp import (
    body_params,
    make_bind,
    make_mlp,
    make_multitask_mlp,
    make_random,
)
from nervenet_jax.models.multi import multi_graph_network
from nervenet_jax.models.nervenet import directed, gnn_states, graph_network, nervenet_parts
from nervenet_jax.models.transfer import TRANSFER_MODES, pad_params, transfer_params
from nervenet_jax.models.treenet import treenet_parts

MODELS = ("nervenet", "treenet", "mlp", "mlp-bind", "mlp-sharing", "mlp-aggregation", "random")
# Models whose weights do not depend on the body's size: they run zero-shot on other sizes
SIZE_FREE = ("nervenet", "treenet", "mlp-bind")
# Models whose weights are shared across bodies (per node type, edge type and kind)
GRAPH_MODELS = ("nervenet", "treenet")
# Models with layers of their own per body (the paper's multi-task MLP baselines)
MULTITASK_MLPS = ("mlp-sharing", "mlp-aggregation")
VALUE_MODES = ("mlp", "gnn", "shared")  # NerveNet-MLP, NerveNet-2, NerveNet-1
AGGREGATIONS = ("mean", "sum", "max")
UPDATES = ("gru", "mlp")
OUTPUT_MODES = ("shared", "per_kind")
EDGE_DIRECTIONS = ("undirected", "directed", "tied")

__all__ = ["AGGREGATIONS", "EDGE_DIRECTIONS", "GRAPH_MODELS", "LAYOUTS", "MATMUL_PRECISIONS",
           "MESSAGE_PASSING", "MODELS", "MULTITASK_MLPS", "OUTPUT_MODES", "PROP_LOOPS",
           "TRANSFER_MODES", "TYPED_MATMULS", "UPDATES", "VALUE_MODES", "WEIGHT_GRADS", "Network",
           "Params", "SIZE_FREE", "body_params", "make_network", "pad_params", "transfer_params"]


def make_network(model: str, graph: PaddedGraph, net, perf=None) -> Network:
    """The actor-critic ``model`` (one of ``MODELS``) over a padded ``graph``.

    ``net`` is a ``config.NetworkConfig`` (what the network is); ``perf`` a
    ``config.PerfConfig`` (how fast it is computed; None: the reference path of
    ``models/nervenet.py``, in float32). A batched ``graph`` (several bodies padded alike,
    ``graph.pad([...])``) gives one network for all of them (``Network.bodies``): NerveNet and
    TreeNet on the union of the graphs (``models/multi.py``), the multi-task MLPs with layers
    per body.
    """
    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}; choose one of {list(MODELS)}")
    if graph.node_mask.ndim not in (1, 2):
        raise ValueError("make_network takes a PaddedGraph of one body or of several")
    if graph.bodies and model in ("mlp", "mlp-bind", "random"):
        raise ValueError(f"the {model} model drives one body; for several bodies use one of "
                         f"{list(GRAPH_MODELS + MULTITASK_MLPS)}")
    matmul = kernels.matmul_for("dot" if perf is None else perf.weight_grad)
    core = gnn_states if perf is None else kernels.make_core(perf)
    if model == "random":
        return make_random(graph)
    if model == "mlp":
        network = make_mlp(graph, tuple(net.mlp_hidden), matmul)
    elif model == "mlp-bind":
        network = make_bind(graph, tuple(net.mlp_hidden), matmul)
    elif model in MULTITASK_MLPS:
        network = make_multitask_mlp(graph, tuple(net.mlp_hidden), matmul,
                                     aggregate=model == "mlp-aggregation")
    else:
        if net.hidden <= net.kind_embed:
            raise ValueError(f"hidden ({net.hidden}) must exceed kind_embed ({net.kind_embed})")
        graph.message_up(directed(net))  # raises now on a directed kind the graph lacks
        parts = (treenet_parts if model == "treenet" else nervenet_parts)(graph, net, matmul)
        build = multi_graph_network if graph.bodies else graph_network
        network = build(parts, graph, net, core, model)
    precision = kernels.precision_of(perf.matmul_precision if perf is not None else "float32")

    def apply(params: Params, obs: jax.Array):
        with jax.default_matmul_precision(precision):
            return network.apply(params, obs)

    return network._replace(apply=apply)
