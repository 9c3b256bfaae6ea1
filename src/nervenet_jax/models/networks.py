"""NerveNet, TreeNet, MLP and Random actor-critics as pure functions of parameter pytrees.

Every network is a ``Network(init, apply)`` over one ``PaddedGraph`` (closed over as constant
arrays): ``apply(params, obs) -> (mean, log_std, value)`` for normalised flat observations of
shape ``(..., observation_size)``; ``mean`` and ``log_std`` have the graph's (padded) action
size, padded actions being zero.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nervenet_jax.graph import EDGE_TYPES, NODE_TYPES, SUPER_KIND, PaddedGraph
from nervenet_jax.models.layers import (
    MATMUL_PRECISIONS,
    TYPED_MATMULS,
    WEIGHT_GRADS,
    Params,
    dense_init,
    dot_precision,
    gru_init,
    matmul,
    mlp,
    mlp_init,
    typed_dense,
    typed_gru,
)

MODELS = ("nervenet", "treenet", "mlp", "random")
VALUE_MODES = ("mlp", "gnn", "shared")  # NerveNet-MLP, NerveNet-2, NerveNet-1
AGGREGATIONS = ("mean", "sum", "max")
UPDATES = ("gru", "mlp")
# "segment": messages along each edge, summed per receiver (segment sums); "dense": per edge type,
# messages from every node, then one padded-adjacency matmul; "senders": "dense" with each edge
# type's messages computed only from the nodes that send one (its adjacency's nonzero columns).
MESSAGE_PASSING = ("segment", "dense", "senders")
# Memory layout of the node states: "batch" keeps (..., N, hidden) throughout; "node" flattens the
# batch and keeps (N, B, hidden), so each per-node-type matmul and each adjacency product is a
# plain (or leading-batch) GEMM with no transpose. Same values, different speed.
LAYOUTS = ("batch", "node")
OUTPUT_MODES = ("shared", "per_kind")
# "undirected": one message function per unordered pair of node types (the original's edge
# types); "directed": a message down the tree (parent to child) and one up use different
# functions, so a node can tell the neighbour towards the root from the one away from it;
# "tied": directed, each direction's function the edge type's shared weights plus a difference
# of its own that starts at zero (an undirected model at initialisation, which training may
# split into directions; the shared weights learn from the messages of both).
EDGE_DIRECTIONS = ("undirected", "directed", "tied")
# How the propagation steps are looped (same values): "scan" (one ``lax.scan``, whose backward
# pass stacks each step's residuals into (steps, ...) buffers) or "unroll" (a Python loop: each
# step's residuals are arrays of their own, no stacking copies; the program grows with the steps)
PROP_LOOPS = ("scan", "unroll")


class Network(NamedTuple):
    """An actor-critic: ``init(key) -> params``; ``apply(params, obs) -> (mean, log_std, v)``."""

    init: Callable[[jax.Array], Params]
    apply: Callable[[Params, jax.Array], tuple[jax.Array, jax.Array, jax.Array]]
    model: str
    uniform: bool = False  # the Random baseline: sample actions uniformly in [-1, 1]


class GNNSpec(NamedTuple):
    """Hyperparameters of the NerveNet / TreeNet propagation model (paper section 4.2)."""

    hidden: int = 64
    kind_embed: int = 32
    prop_steps: int = 4
    aggregation: str = "mean"
    update: str = "gru"
    message_passing: str = "segment"
    output: str = "shared"
    output_hidden: tuple[int, ...] = (64, 64)
    value: str = "mlp"
    value_hidden: tuple[int, ...] = (64, 64)
    matmul_precision: str = "float32"  # one of layers.MATMUL_PRECISIONS, for every model
    typed_matmul: str = "gather"  # one of layers.TYPED_MATMULS
    layout: str = "batch"  # one of LAYOUTS
    weight_grad: str = "dot"  # one of layers.WEIGHT_GRADS, for every model
    edge_direction: str = "undirected"  # one of EDGE_DIRECTIONS
    # with a direction: only messages up the tree from nodes of these kinds get their own
    # function (every other message uses its edge type's, both ways); empty: every kind
    directed_kinds: tuple[str, ...] = ()
    prop_loop: str = "unroll"  # one of PROP_LOOPS


def _check(value: str, allowed: tuple[str, ...], what: str) -> None:
    if value not in allowed:
        raise ValueError(f"unknown {what} {value!r}; choose one of {list(allowed)}")


def check_spec(spec: GNNSpec) -> None:
    """``ValueError`` naming the bad field of ``spec``."""
    _check(spec.aggregation, AGGREGATIONS, "aggregation")
    _check(spec.update, UPDATES, "update")
    _check(spec.message_passing, MESSAGE_PASSING, "message passing")
    _check(spec.output, OUTPUT_MODES, "output mode")
    _check(spec.value, VALUE_MODES, "value mode")
    _check(spec.matmul_precision, tuple(MATMUL_PRECISIONS), "matmul precision")
    _check(spec.typed_matmul, TYPED_MATMULS, "typed matmul")
    _check(spec.layout, LAYOUTS, "layout")
    _check(spec.weight_grad, WEIGHT_GRADS, "weight gradient")
    _check(spec.edge_direction, EDGE_DIRECTIONS, "edge direction")
    _check(spec.prop_loop, PROP_LOOPS, "propagation loop")
    if spec.directed_kinds and spec.edge_direction == "undirected":
        raise ValueError(f"directed_kinds {list(spec.directed_kinds)} needs edge_direction "
                         f"'directed' or 'tied'; set one, or leave directed_kinds empty")
    if spec.hidden <= spec.kind_embed:
        raise ValueError(f"hidden ({spec.hidden}) must exceed kind_embed ({spec.kind_embed})")
    if spec.prop_steps < 0:
        raise ValueError(f"prop_steps must be >= 0, got {spec.prop_steps}")


# -- the graph network core ------------------------------------------------------------------
def gnn_init(key: jax.Array, g: PaddedGraph, spec: GNNSpec) -> Params:
    k_in, k_kind, k_msg, k_up = jax.random.split(key, 4)
    h, k_obs = spec.hidden, int(g.obs_index.shape[-1])
    params = {
        "input": dense_init(k_in, k_obs, h - spec.kind_embed, 1.0, len(NODE_TYPES)),
        "kind_embed": 0.1 * jax.random.normal(k_kind, (len(g.kinds), spec.kind_embed)),
        # one function per edge type, two for "directed"; "tied" adds the differences below
        "message": dense_init(k_msg, h, h, 1.0,
                              len(EDGE_TYPES) * (2 if spec.edge_direction == "directed" else 1)),
    }
    if spec.edge_direction == "tied":
        params["message_delta"] = {"w": jnp.zeros((2 * len(EDGE_TYPES), h, h)),
                                   "b": jnp.zeros((2 * len(EDGE_TYPES), h))}
    if spec.update == "gru":
        params["update"] = gru_init(k_up, h, h, len(NODE_TYPES))
    else:
        params["update"] = dense_init(k_up, 2 * h, h, 1.0, len(NODE_TYPES))
    return params


def _directed(spec: GNNSpec) -> bool | tuple[str, ...]:
    """Which messages up the tree have functions of their own (``PaddedGraph.message_up``):
    none (undirected), those from the kinds ``directed_kinds`` names, or all."""
    if spec.edge_direction == "undirected":
        return False
    return tuple(spec.directed_kinds) or True


def message_params(p: Params, spec: GNNSpec) -> Params:
    """The message functions' weights, one set per index of ``_edge_types``: ``p["message"]``,
    or for "tied" directions the shared per-type weights plus each direction's difference."""
    if spec.edge_direction != "tied":
        return p["message"]
    return jax.tree_util.tree_map(lambda shared, delta: jnp.concatenate([shared, shared]) + delta,
                                  p["message"], p["message_delta"])


def _edge_types(g: PaddedGraph, spec: GNNSpec) -> np.ndarray:
    """Per edge, the index of its message function."""
    return g.message_type(_directed(spec))


def _node_axis(spec: GNNSpec) -> int:
    return 0 if spec.layout == "node" else -2


def gnn_states(p: Params, g: PaddedGraph, obs: jax.Array, spec: GNNSpec) -> jax.Array:
    """Node states after ``prop_steps`` rounds of message passing, in ``spec.layout``:
    ``(..., N, H)`` ("batch") or ``(N, B, H)`` ("node", the leading axes of ``obs`` flattened
    into ``B``)."""
    prec = dot_precision(spec.matmul_precision)
    ax, impl, wg = _node_axis(spec), spec.typed_matmul, spec.weight_grad
    if spec.layout == "node":
        x = jnp.moveaxis(obs.reshape(-1, obs.shape[-1])[:, g.obs_index], 1, 0)  # (N, B, k)
        x = x * g.obs_mask[:, None, :]
        col = (slice(None), None, None)  # per-node constants broadcast over (B, H)
    else:
        x = obs[..., g.obs_index] * g.obs_mask
        col = (slice(None), None)
    node_mask = g.node_mask.astype(obs.dtype)[col]
    e = jnp.tanh(typed_dense(p["input"], x, g.node_type, prec, impl, ax, wg))
    kind = p["kind_embed"][g.node_kind][col[:-1]]
    h0 = jnp.concatenate([e, jnp.broadcast_to(kind, e.shape[:-1] + kind.shape[-1:])], -1)
    h0 = h0 * node_mask
    aggregate = _aggregator(g, spec)
    message = message_params(p, spec)

    def propagate(h: jax.Array, _: None) -> tuple[jax.Array, None]:
        agg = aggregate(message, h)
        if spec.update == "gru":
            new = typed_gru(p["update"], agg, h, g.node_type, prec, impl, ax, wg)
        else:
            new = jnp.tanh(typed_dense(p["update"], jnp.concatenate([agg, h], -1), g.node_type,
                                       prec, impl, ax, wg))
        return new * node_mask, None

    if spec.prop_loop == "unroll":
        h = h0
        for _ in range(spec.prop_steps):
            h, _ = propagate(h, None)
        return h
    h, _ = jax.lax.scan(propagate, h0, None, length=spec.prop_steps)
    return h


def _aggregator(g: PaddedGraph, spec: GNNSpec) -> Callable[[Params, jax.Array], jax.Array]:
    """Message (tanh MLP per edge type) + aggregation over in-coming edges, as ``f(p, h)``
    for node states in ``spec.layout``."""
    n = g.num_nodes
    prec = dot_precision(spec.matmul_precision)
    node_major = spec.layout == "node"
    edge_mask = g.edge_mask.astype(jnp.float32)
    in_degree = jax.ops.segment_sum(edge_mask, g.receivers, num_segments=n)
    inv_degree = (1.0 / jnp.maximum(in_degree, 1.0))[:, None]
    if node_major:
        inv_degree = inv_degree[:, None]

    if spec.message_passing in ("dense", "senders") and spec.aggregation != "max":
        present = np.unique(_edge_types(g, spec)[np.asarray(g.edge_mask)])
        adjacency = g.adjacency(_directed(spec))[present]  # (T', R, S)
        if spec.message_passing == "senders":
            return _senders_aggregator(g, adjacency, present, inv_degree, spec)

        def dense_agg(p: Params, h: jax.Array) -> jax.Array:
            w, b = p["w"][present], p["b"][present]
            if node_major:  # per edge type: messages (S, B, K), then one (R, S) @ (S, B*K) GEMM
                agg = sum(jnp.einsum("rs,s...k->r...k", adjacency[t],
                                     jnp.tanh(matmul(h, w[t], prec, spec.weight_grad) + b[t]),
                                     precision=prec) for t in range(len(present)))
            else:
                msgs = jnp.tanh(jnp.einsum("...nh,thk->...tnk", h, w, precision=prec)
                                + b[:, None, :])
                agg = jnp.einsum("trs,...tsk->...rk", adjacency, msgs, precision=prec)
            return agg * inv_degree if spec.aggregation == "mean" else agg

        return dense_agg

    edge_type = _edge_types(g, spec)

    def segment_agg(p: Params, h: jax.Array) -> jax.Array:
        if node_major:
            msgs = jnp.tanh(typed_dense(p, h[g.senders], edge_type, prec, spec.typed_matmul, 0,
                                        spec.weight_grad))
        else:
            msgs = jnp.tanh(typed_dense(p, h[..., g.senders, :], edge_type, prec,
                                        spec.typed_matmul))  # (..., E, H)
            msgs = jnp.moveaxis(msgs, -2, 0)  # segment ops reduce over the leading axis
        if spec.aggregation == "max":
            msgs = jnp.where(g.edge_mask.reshape((-1,) + (1,) * (msgs.ndim - 1)), msgs, -jnp.inf)
            agg = jax.ops.segment_max(msgs, g.receivers, num_segments=n)
            agg = jnp.where(jnp.isfinite(agg), agg, 0.0)
        else:
            msgs = msgs * edge_mask.reshape((-1,) + (1,) * (msgs.ndim - 1))
            agg = jax.ops.segment_sum(msgs, g.receivers, num_segments=n)
        agg = agg if node_major else jnp.moveaxis(agg, 0, -2)
        return agg * inv_degree if spec.aggregation == "mean" else agg

    return segment_agg


def _senders_aggregator(g: PaddedGraph, adjacency: jax.Array, present: np.ndarray,
                        inv_degree: jax.Array, spec: GNNSpec
                        ) -> Callable[[Params, jax.Array], jax.Array]:
    """Dense aggregation over each edge type's senders only: for type ``t`` the messages of the
    nodes ``cols[t]`` that send a ``t`` edge; the messages of all types, stacked along the
    sender axis, then go through one (receivers x stacked senders) matmul with the blocks
    ``adjacency[t][:, cols[t]]`` side by side, so the aggregate is written once, not per type."""
    prec = dot_precision(spec.matmul_precision)
    node_major = spec.layout == "node"
    types, real = _edge_types(g, spec), np.asarray(g.edge_mask)
    senders = np.asarray(g.senders)
    cols = [np.unique(senders[real & (types == t)]) for t in present]
    block = jnp.concatenate([adjacency[t][:, c] for t, c in enumerate(cols)], 1)  # (R, sum S_t)

    def agg_fn(p: Params, h: jax.Array) -> jax.Array:
        w, b = p["w"][present], p["b"][present]
        msgs = [jnp.tanh(matmul(h[c] if node_major else h[..., c, :], w[t], prec,
                                spec.weight_grad) + b[t]) for t, c in enumerate(cols)]
        if node_major:  # (sum S_t, B, K)
            agg = jnp.einsum("rs,s...k->r...k", block, jnp.concatenate(msgs, 0), precision=prec)
        else:  # (..., sum S_t, K)
            agg = jnp.einsum("rs,...sk->...rk", block, jnp.concatenate(msgs, -2), precision=prec)
        return agg * inv_degree if spec.aggregation == "mean" else agg

    return agg_fn


def _pooled(h: jax.Array, g: PaddedGraph, spec: GNNSpec, lead: tuple[int, ...]) -> jax.Array:
    """The mean over real nodes of states in ``spec.layout``, as ``lead + (H,)``."""
    ax = _node_axis(spec)
    m = g.node_mask.astype(h.dtype)
    m = m.reshape((-1,) + (1,) * (h.ndim - 1)) if ax == 0 else m[:, None]
    mean = jnp.sum(h * m, axis=ax) / jnp.maximum(jnp.sum(m), 1.0)
    return mean.reshape(lead + mean.shape[-1:])


def _node_rows(h: jax.Array, index: jax.Array | int, spec: GNNSpec) -> jax.Array:
    """The states of the nodes ``index`` (keeping the layout's node axis for an array)."""
    return h[index] if spec.layout == "node" else h[..., index, :]


# -- the actor-critics -----------------------------------------------------------------------
def make_network(model: str, graph: PaddedGraph, spec: GNNSpec = GNNSpec(),
                 mlp_hidden: tuple[int, ...] = (64, 64)) -> Network:
    """The actor-critic ``model`` (one of ``MODELS``) over the padded ``graph``."""
    _check(model, MODELS, "model")
    if graph.node_mask.ndim != 1:
        raise ValueError("make_network takes one (unbatched) PaddedGraph; use graph.index(i)")
    if model == "mlp":
        _check(spec.weight_grad, WEIGHT_GRADS, "weight gradient")
        return _mlp_network(graph, mlp_hidden, dot_precision(spec.matmul_precision),
                            spec.weight_grad)
    if model == "random":
        return _random_network(graph)
    check_spec(spec)
    graph.message_up(_directed(spec))  # raises now on a directed kind the graph lacks
    if model == "treenet":
        if SUPER_KIND not in graph.kinds:
            raise ValueError("TreeNet needs the star graph: from_mjcf(..., star=True)")
        return _treenet(graph, spec)
    return _nervenet(graph, spec)


def _value_init(key: jax.Array, g: PaddedGraph, spec: GNNSpec) -> Params:
    k1, k2 = jax.random.split(key)
    if spec.value == "mlp":
        return {"mlp": mlp_init(k1, [g.observation_size, *spec.value_hidden, 1])}
    head = {"head": mlp_init(k2, [spec.hidden, *spec.value_hidden, 1])}
    if spec.value == "gnn":
        head["gnn"] = gnn_init(k1, g, spec)
    return head


def _value_apply(p: Params, g: PaddedGraph, obs: jax.Array, h: jax.Array,
                 spec: GNNSpec) -> jax.Array:
    """The value of ``obs``; ``h`` are the policy's node states in ``spec.layout``."""
    prec, wg = dot_precision(spec.matmul_precision), spec.weight_grad
    if spec.value == "mlp":
        return mlp(p["mlp"], obs, precision=prec, weight_grad=wg)[..., 0]
    if spec.value == "gnn":
        h = gnn_states(p["gnn"], g, obs, spec)
    return mlp(p["head"], _pooled(h, g, spec, obs.shape[:-1]), precision=prec,
               weight_grad=wg)[..., 0]


def _nervenet(g: PaddedGraph, spec: GNNSpec) -> Network:
    slots = g.max_slots
    n_kinds = len(g.kinds)
    act_mask = g.act_mask.astype(jnp.float32)

    def init(key: jax.Array) -> Params:
        k_gnn, k_out, k_val = jax.random.split(key, 3)
        types = n_kinds if spec.output == "per_kind" else None
        return {
            "gnn": gnn_init(k_gnn, g, spec),
            "output": mlp_init(k_out, [spec.hidden, *spec.output_hidden, slots], 0.01, types),
            "log_std": jnp.zeros(n_kinds),
            "value": _value_init(k_val, g, spec),
        }

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        h = gnn_states(p["gnn"], g, obs, spec)
        out = mlp(p["output"], _node_rows(h, g.act_node, spec),
                  type_ids=g.act_kind if spec.output == "per_kind" else None,
                  precision=dot_precision(spec.matmul_precision), impl=spec.typed_matmul,
                  node_axis=_node_axis(spec), weight_grad=spec.weight_grad)
        slot = jax.nn.one_hot(g.act_slot, slots)
        if spec.layout == "node":  # (A, B, slots) -> (..., A)
            mean = jnp.sum(out * slot[:, None, :], axis=-1).T.reshape(obs.shape[:-1] + (-1,))
        else:
            mean = jnp.sum(out * slot, axis=-1)
        mean = mean * act_mask
        log_std = jnp.broadcast_to(p["log_std"][g.act_kind] * act_mask, mean.shape)
        return mean, log_std, _value_apply(p["value"], g, obs, h, spec)

    return Network(init, apply, "nervenet")


def _treenet(g: PaddedGraph, spec: GNNSpec) -> Network:
    super_node = int(np.argmax(np.asarray(g.node_kind) == g.kinds.index(SUPER_KIND)))
    n_act, n_kinds = g.num_actions, len(g.kinds)
    act_mask = g.act_mask.astype(jnp.float32)

    def init(key: jax.Array) -> Params:
        k_gnn, k_out, k_val = jax.random.split(key, 3)
        return {
            "gnn": gnn_init(k_gnn, g, spec),
            "output": mlp_init(k_out, [spec.hidden, *spec.output_hidden, n_act], 0.01),
            "log_std": jnp.zeros(n_kinds),
            "value": _value_init(k_val, g, spec),
        }

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        h = gnn_states(p["gnn"], g, obs, spec)
        mean = mlp(p["output"], _node_rows(h, super_node, spec),
                   precision=dot_precision(spec.matmul_precision), weight_grad=spec.weight_grad)
        mean = mean.reshape(obs.shape[:-1] + mean.shape[-1:]) * act_mask
        log_std = jnp.broadcast_to(p["log_std"][g.act_kind] * act_mask, mean.shape)
        return mean, log_std, _value_apply(p["value"], g, obs, h, spec)

    return Network(init, apply, "treenet")


def _mlp_network(g: PaddedGraph, hidden: tuple[int, ...], precision: str,
                 weight_grad: str = "dot") -> Network:
    n_obs, n_act = g.observation_size, g.num_actions
    act_mask = g.act_mask.astype(jnp.float32)

    def init(key: jax.Array) -> Params:
        k_pi, k_v = jax.random.split(key)
        return {"policy": mlp_init(k_pi, [n_obs, *hidden, n_act], 0.01),
                "log_std": jnp.zeros(n_act),
                "value": mlp_init(k_v, [n_obs, *hidden, 1])}

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        mean = mlp(p["policy"], obs, precision=precision, weight_grad=weight_grad) * act_mask
        log_std = jnp.broadcast_to(p["log_std"] * act_mask, mean.shape)
        return mean, log_std, mlp(p["value"], obs, precision=precision,
                                  weight_grad=weight_grad)[..., 0]

    return Network(init, apply, "mlp")


def _random_network(g: PaddedGraph) -> Network:
    n_act = g.num_actions

    def init(key: jax.Array) -> Params:
        return {"log_std": jnp.zeros(n_act)}

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        shape = obs.shape[:-1] + (n_act,)
        return jnp.zeros(shape), jnp.broadcast_to(p["log_std"], shape), jnp.zeros(obs.shape[:-1])

    return Network(init, apply, "random", uniform=True)
