"""TreeNet (paper section 5.1): the graph network on the star graph, every node linked to one
super node whose final state alone drives all actions through one MLP."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from nervenet_jax.graph import SUPER_KIND, PaddedGraph
from nervenet_jax.models.layers import Matmul, Network, Params, mlp, mlp_init
from nervenet_jax.models.nervenet import Core, gnn_init, gnn_states, value_apply, value_init


def make_treenet(g: PaddedGraph, net, core: Core = gnn_states,
                 matmul: Matmul = jnp.matmul) -> Network:
    """The TreeNet actor-critic on the star graph ``g`` (``graph.from_mjcf(..., star=True)``)."""
    if SUPER_KIND not in g.kinds:
        raise ValueError("TreeNet needs the star graph: from_mjcf(..., star=True)")
    super_node = int(np.argmax(np.asarray(g.node_kind) == g.kinds.index(SUPER_KIND)))
    act_mask = g.act_mask.astype(jnp.float32)

    def init(key: jax.Array) -> Params:
        k_gnn, k_out, k_val = jax.random.split(key, 3)
        return {"gnn": gnn_init(k_gnn, g, net),
                "output": mlp_init(k_out, [net.hidden, *net.mlp_hidden, g.num_actions], 0.01),
                "log_std": jnp.zeros(len(g.kinds)),
                "value": value_init(k_val, g, net)}

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        h = core(p["gnn"], g, obs, net)
        mean = mlp(p["output"], h[..., super_node, :], matmul) * act_mask
        log_std = jnp.broadcast_to(p["log_std"][g.act_kind] * act_mask, mean.shape)
        return mean, log_std, value_apply(p["value"], g, obs, h, net, core, matmul)

    return Network(init, apply, "treenet")
