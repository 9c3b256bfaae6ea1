"""TreeNet (paper section 5.1): the graph network on the star graph, every node linked to one
super node whose final state alone drives all actions through one MLP."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from nervenet_jax.graph import SUPER_KIND, PaddedGraph
from nervenet_jax.models.layers import Matmul, Network, Params, mlp, mlp_init
from nervenet_jax.models.nervenet import (
    Core,
    GraphParts,
    gnn_init,
    gnn_states,
    graph_network,
    value_head,
    value_init,
)


def treenet_parts(g: PaddedGraph, net, matmul: Matmul = jnp.matmul) -> GraphParts:
    """TreeNet's parameters and output (one MLP of the super node's state to every action) on
    the star graph ``g`` (one graph, or several padded alike)."""
    if SUPER_KIND not in g.kinds:
        raise ValueError("TreeNet needs the star graph: from_mjcf(..., star=True)")
    super_kind = g.kinds.index(SUPER_KIND)

    def init(key: jax.Array) -> Params:
        k_gnn, k_out, k_val = jax.random.split(key, 3)
        return {"gnn": gnn_init(k_gnn, g, net),
                "output": mlp_init(k_out, [net.hidden, *net.mlp_hidden, g.num_actions], 0.01),
                "log_std": jnp.zeros(len(g.kinds)),
                "value": value_init(k_val, g, net)}

    def heads(p: Params, g: PaddedGraph, obs: jax.Array, h: jax.Array, hv: jax.Array | None):
        act_mask = g.act_mask.astype(h.dtype)
        super_node = jnp.argmax(g.node_kind == super_kind)
        mean = mlp(p["output"], jnp.take(h, super_node, axis=-2), matmul) * act_mask
        log_std = jnp.broadcast_to(p["log_std"][g.act_kind] * act_mask, mean.shape)
        return mean, log_std, value_head(p["value"], g, obs, hv, net, matmul)

    return GraphParts(init, heads)


def make_treenet(g: PaddedGraph, net, core: Core = gnn_states,
                 matmul: Matmul = jnp.matmul) -> Network:
    """The TreeNet actor-critic on the star graph ``g`` (``graph.from_mjcf(..., star=True)``)."""
    return graph_network(treenet_parts(g, net, matmul), g, net, core, "treenet")
