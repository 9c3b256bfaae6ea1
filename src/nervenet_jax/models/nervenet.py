"""NerveNet as paper section 4 writes it, in plain jax: the reference every fast kernel meets.

A body is a graph (``graph.PaddedGraph``): nodes of three types (root, joint, body), each of a
*kind* (``lefthip``, ``ankle`` ...), edges of six types along the kinematic tree. One forward
pass, for observations ``obs`` of shape ``(..., observation_size)``:

1. **Input model** (4.2.1): each node reads its slice of the observation; a per-node-type
   linear map and tanh give ``e``, and a learned embedding of the node's kind is appended:
   ``h0 = [tanh(W_type x + b_type), kind_embed[kind]]``.
2. **Messages** (4.2.2): along every edge, ``m = tanh(W_e h_sender + b_e)``, one function per
   edge type (``directed``: a second one for messages up the tree; without ``edge_types``,
   one function for every edge type, as appendix A.4's "disable edge type").
3. **Aggregation**: the mean (or sum, or max) of the messages a node receives.
4. **Update**: a GRU per node type, ``h <- GRU_type(aggregate, h)``.
5. Steps 2-4 are repeated ``prop_steps`` (T) times with the same weights.
6. **Output model** (4.2.3): one MLP shared by every actuated node (or one per kind) maps the
   final state to the node's actions' means; one log-std per kind.
7. **Value**: an MLP of the flat observation (NerveNet-MLP), or the mean node state of the
   policy's graph network (NerveNet-1) or of a second one (NerveNet-2).

Parameters are nested dicts of arrays; ``models/kernels.py`` computes step 1-5 faster
(node-major layouts, dense adjacency products, split-K gradients) from the same parameters.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from nervenet_jax.graph import NODE_TYPES, PaddedGraph, message_functions
from nervenet_jax.models.layers import (
    Matmul,
    Network,
    Params,
    dense_init,
    gru_init,
    mlp,
    mlp_init,
)

# The graph network's node states: ``core(p, g, obs, net) -> (..., N, hidden)``.
Core = Callable[[Params, PaddedGraph, jax.Array, object], jax.Array]


def directed(net) -> bool | tuple[str, ...]:
    """Which messages up the tree have functions of their own: none, those sent by the kinds
    ``net.directed_kinds`` names, or all."""
    if net.edge_direction == "undirected":
        return False
    return tuple(net.directed_kinds) or True


def gnn_init(key: jax.Array, g: PaddedGraph, net) -> Params:
    """Input, kind-embedding, message and update weights of one graph network."""
    k_in, k_kind, k_msg, k_up = jax.random.split(key, 4)
    h, k_obs, types = net.hidden, int(g.obs_index.shape[-1]), len(NODE_TYPES)
    functions = message_functions(net.edge_direction == "directed", net.edge_types)
    params = {"input": dense_init(k_in, k_obs, h - net.kind_embed, 1.0, types),
              "kind_embed": 0.1 * jax.random.normal(k_kind, (len(g.kinds), net.kind_embed)),
              "message": dense_init(k_msg, h, h, 1.0, functions)}
    if net.edge_direction == "tied":  # shared weights plus a difference per direction
        both = message_functions(True, net.edge_types)
        params["message_delta"] = {"w": jnp.zeros((both, h, h)), "b": jnp.zeros((both, h))}
    params["update"] = (gru_init(k_up, h, h, types) if net.update == "gru"
                        else dense_init(k_up, 2 * h, h, 1.0, types))
    return params


def message_weights(p: Params, net) -> Params:
    """One (w, b) per message function; for ``tied``, the shared weights plus each direction's
    difference."""
    if net.edge_direction != "tied":
        return p["message"]
    return jax.tree_util.tree_map(lambda shared, delta: jnp.concatenate([shared, shared]) + delta,
                                  p["message"], p["message_delta"])


def typed(p: Params, x: jax.Array, types: jax.Array) -> jax.Array:
    """Row ``n`` of ``x`` (``(..., N, in)``) through the weights of its type ``types[n]``."""
    return jnp.einsum("...ni,nio->...no", x, p["w"][types]) + p["b"][types]


def gru(p: Params, x: jax.Array, h: jax.Array, types: jax.Array) -> jax.Array:
    """A GRU cell with one set of weights per node type."""
    xr, xz, xn = jnp.split(typed(p["x"], x, types), 3, axis=-1)
    hr, hz, hn = jnp.split(typed(p["h"], h, types), 3, axis=-1)
    r, z = jax.nn.sigmoid(xr + hr), jax.nn.sigmoid(xz + hz)
    return (1.0 - z) * jnp.tanh(xn + r * hn) + z * h


def aggregate(msgs: jax.Array, g: PaddedGraph, how: str) -> jax.Array:
    """Per receiver, the mean / sum / max of its incoming messages (``(..., E, H)`` ->
    ``(..., N, H)``; padding edges count for nothing, a node without messages gets zeros)."""
    n, real = g.num_nodes, g.edge_mask[:, None]
    msgs = jnp.moveaxis(msgs, -2, 0)  # segment ops reduce over the leading axis
    real = real.reshape(real.shape[:1] + (1,) * (msgs.ndim - 2) + real.shape[1:])
    if how == "max":
        agg = jax.ops.segment_max(jnp.where(real, msgs, -jnp.inf), g.receivers, n)
        agg = jnp.where(jnp.isfinite(agg), agg, 0.0)
    else:
        agg = jax.ops.segment_sum(msgs * real, g.receivers, n)
        if how == "mean":
            degree = jax.ops.segment_sum(g.edge_mask.astype(msgs.dtype), g.receivers, n)
            agg = agg / jnp.maximum(degree, 1.0).reshape((n,) + (1,) * (agg.ndim - 1))
    return jnp.moveaxis(agg, 0, -2)


def gnn_states(p: Params, g: PaddedGraph, obs: jax.Array, net) -> jax.Array:
    """Node states after ``net.prop_steps`` rounds of message passing, ``(..., N, hidden)``."""
    node_mask = g.node_mask[:, None].astype(obs.dtype)
    x = obs[..., g.obs_index] * g.obs_mask  # (..., N, K): each node's observation slice
    e = jnp.tanh(typed(p["input"], x, g.node_type))
    kind = jnp.broadcast_to(p["kind_embed"][g.node_kind], e.shape[:-1] + (net.kind_embed,))
    h = jnp.concatenate([e, kind], -1) * node_mask
    weights = message_weights(p, net)
    functions = g.message_type(directed(net), net.edge_types)
    for _ in range(net.prop_steps):
        msgs = jnp.tanh(typed(weights, h[..., g.senders, :], functions))  # (..., E, H)
        agg = aggregate(msgs, g, net.aggregation)
        if net.update == "gru":
            h = gru(p["update"], agg, h, g.node_type)
        else:
            h = jnp.tanh(typed(p["update"], jnp.concatenate([agg, h], -1), g.node_type))
        h = h * node_mask
    return h


def node_mean(h: jax.Array, g: PaddedGraph) -> jax.Array:
    """The mean state over the real nodes, ``(..., hidden)``."""
    m = g.node_mask[:, None].astype(h.dtype)
    return jnp.sum(h * m, axis=-2) / jnp.maximum(jnp.sum(m), 1.0)


def value_init(key: jax.Array, g: PaddedGraph, net) -> Params:
    k1, k2 = jax.random.split(key)
    if net.value == "mlp":
        return {"mlp": mlp_init(k1, [g.observation_size, *net.mlp_hidden, 1])}
    head = {"head": mlp_init(k2, [net.hidden, *net.mlp_hidden, 1])}
    if net.value == "gnn":
        head["gnn"] = gnn_init(k1, g, net)
    return head


def value_states(p: Params, g: PaddedGraph, obs: jax.Array, h: jax.Array, net,
                 core: Core) -> jax.Array | None:
    """The node states the value reads: the policy's (NerveNet-1), a second graph network's
    (NerveNet-2), or none (NerveNet-MLP reads the flat observation)."""
    if net.value == "mlp":
        return None
    return core(p["gnn"], g, obs, net) if net.value == "gnn" else h


def value_head(p: Params, g: PaddedGraph, obs: jax.Array, hv: jax.Array | None, net,
               matmul: Matmul) -> jax.Array:
    """V(obs) from the flat observation (NerveNet-MLP) or the mean of the states ``hv``."""
    if net.value == "mlp":
        return mlp(p["mlp"], obs, matmul)[..., 0]
    return mlp(p["head"], node_mean(hv, g), matmul)[..., 0]


class GraphParts(NamedTuple):
    """A graph-network actor-critic cut where several bodies share one pass of message
    passing (``models/multi.py``): ``init(key)``, and ``heads(p, g, obs, h, hv) -> (mean,
    log_std, value)`` from the node states ``h`` of the policy and ``hv`` of the value
    (``value_states``). ``heads`` reads ``g`` only as arrays, so it can be vmapped over the
    bodies of a batched graph."""

    init: Callable[[jax.Array], Params]
    heads: Callable[..., tuple[jax.Array, jax.Array, jax.Array]]


def nervenet_parts(g: PaddedGraph, net, matmul: Matmul = jnp.matmul) -> GraphParts:
    """NerveNet's parameters and output model (per actuated node, paper 4.2.3) on ``g``
    (one graph, or several padded alike)."""
    slots, n_kinds = g.max_slots, len(g.kinds)

    def init(key: jax.Array) -> Params:
        k_gnn, k_out, k_val = jax.random.split(key, 3)
        types = n_kinds if net.output == "per_kind" else None
        return {"gnn": gnn_init(k_gnn, g, net),
                "output": mlp_init(k_out, [net.hidden, *net.mlp_hidden, slots], 0.01, types),
                "log_std": jnp.zeros(n_kinds),
                "value": value_init(k_val, g, net)}

    def heads(p: Params, g: PaddedGraph, obs: jax.Array, h: jax.Array, hv: jax.Array | None):
        act_mask = g.act_mask.astype(h.dtype)
        x = h[..., g.act_node, :]  # the actuated nodes' states, one row per action
        for i, layer in enumerate(p["output"]):
            x = typed(layer, x, g.act_kind) if net.output == "per_kind" else \
                matmul(x, layer["w"]) + layer["b"]
            x = jnp.tanh(x) if i < len(p["output"]) - 1 else x
        slot = jax.nn.one_hot(g.act_slot, slots, dtype=x.dtype)
        mean = jnp.sum(x * slot, axis=-1) * act_mask  # each action's slot of its node
        log_std = jnp.broadcast_to(p["log_std"][g.act_kind] * act_mask, mean.shape)
        return mean, log_std, value_head(p["value"], g, obs, hv, net, matmul)

    return GraphParts(init, heads)


def graph_network(parts: GraphParts, g: PaddedGraph, net, core: Core, model: str) -> Network:
    """The actor-critic of ``parts`` on the single graph ``g``, node states from ``core``."""

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        h = core(p["gnn"], g, obs, net)
        return parts.heads(p, g, obs, h, value_states(p["value"], g, obs, h, net, core))

    return Network(parts.init, apply, model)


def make_nervenet(g: PaddedGraph, net, core: Core = gnn_states,
                  matmul: Matmul = jnp.matmul) -> Network:
    """The NerveNet actor-critic on graph ``g``; ``core`` computes the node states."""
    return graph_network(nervenet_parts(g, net, matmul), g, net, core, "nervenet")
