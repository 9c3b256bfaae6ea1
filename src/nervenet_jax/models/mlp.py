"""The MLP actor-critic of the flat observation (the paper's baseline) and the uniform-random
policy of the transfer tables."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from nervenet_jax.graph import PaddedGraph
from nervenet_jax.models.layers import Matmul, Network, Params, dense_init, mlp, mlp_init


def make_mlp(g: PaddedGraph, hidden: tuple[int, ...] = (64, 64),
             matmul: Matmul = jnp.matmul) -> Network:
    """Policy and value MLPs of the flat observation; one log-std per action."""
    n_obs, n_act = g.observation_size, g.num_actions
    act_mask = g.act_mask.astype(jnp.float32)

    def init(key: jax.Array) -> Params:
        k_pi, k_v = jax.random.split(key)
        return {"policy": mlp_init(k_pi, [n_obs, *hidden, n_act], 0.01),
                "log_std": jnp.zeros(n_act),
                "value": mlp_init(k_v, [n_obs, *hidden, 1])}

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        mean = mlp(p["policy"], obs, matmul) * act_mask
        log_std = jnp.broadcast_to(p["log_std"] * act_mask, mean.shape)
        return mean, log_std, mlp(p["value"], obs, matmul)[..., 0]

    return Network(init, apply, "mlp")


def make_random(g: PaddedGraph) -> Network:
    """Actions uniform in [-1, 1] (``Network.uniform``), a zero value."""
    n_act = g.num_actions

    def init(key: jax.Array) -> Params:
        return {"log_std": jnp.zeros(n_act)}

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        shape = obs.shape[:-1] + (n_act,)
        return jnp.zeros(shape), jnp.broadcast_to(p["log_std"], shape), jnp.zeros(obs.shape[:-1])

    return Network(init, apply, "random", uniform=True)


def _per_body(layer: Params, x: jax.Array) -> jax.Array:
    """Body ``b``'s rows ``x[b]`` (``(B, ..., in)``) through its own weights ``w[b]``."""
    b = layer["b"].reshape(layer["b"].shape[:1] + (1,) * (x.ndim - 2) + layer["b"].shape[1:])
    return jnp.einsum("b...i,bio->b...o", x, layer["w"]) + b


def make_multitask_mlp(g: PaddedGraph, hidden: tuple[int, ...] = (64, 64),
                       matmul: Matmul = jnp.matmul, aggregate: bool = False) -> Network:
    """The paper's multi-task MLP baselines (section 5.3) over the bodies of ``g``.

    ``mlp-sharing``: each body its own input and output layers, the hidden layers between
    them shared. ``mlp-aggregation`` (``aggregate``): the input layer shared too, as the paper
    writes it: each observation entry times one learned hidden-size vector, the products
    summed, so the input no longer depends on the body's size (nor on which entry is which).
    The policy and the value are two such MLPs; the log-std is per body and action.
    ``g`` batched (B bodies): ``apply`` takes ``(B, ..., observation_size)``; one graph: as
    every single-body network, ``(..., observation_size)``.
    """
    bodies = max(g.bodies, 1)
    n_obs, n_act = g.observation_size, g.num_actions
    act_mask = g.act_mask.astype(jnp.float32).reshape(bodies, n_act)

    def stacked(key: jax.Array, n_in: int, n_out: int, scale: float) -> Params:
        keys = jax.random.split(key, bodies)
        layers = [dense_init(k, n_in, n_out, scale) for k in keys]
        return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *layers)

    def tower(key: jax.Array, n_out: int, out_scale: float) -> Params:
        k_in, k_mid, k_out = jax.random.split(key, 3)
        first = (dense_init(k_in, 1, hidden[0], 2 ** 0.5) if aggregate
                 else stacked(k_in, n_obs, hidden[0], 2 ** 0.5))
        between = mlp_init(k_mid, list(hidden), 2 ** 0.5) if len(hidden) > 1 else []
        return {"input": first, "hidden": between,
                "output": stacked(k_out, hidden[-1], n_out, out_scale)}

    def run(p: Params, x: jax.Array) -> jax.Array:
        if aggregate:
            x = jnp.sum(x, axis=-1, keepdims=True) @ p["input"]["w"] + p["input"]["b"]
        else:
            x = _per_body(p["input"], x)
        x = jnp.tanh(x)
        for layer in p["hidden"]:
            x = jnp.tanh(matmul(x, layer["w"]) + layer["b"])
        return _per_body(p["output"], x)

    def init(key: jax.Array) -> Params:
        k_pi, k_v = jax.random.split(key)
        return {"policy": tower(k_pi, n_act, 0.01), "log_std": jnp.zeros((bodies, n_act)),
                "value": tower(k_v, 1, 1.0)}

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        x = obs if g.bodies else obs[None]
        mask = act_mask.reshape((bodies,) + (1,) * (x.ndim - 2) + (n_act,))
        mean = run(p["policy"], x) * mask
        log_std = jnp.broadcast_to(p["log_std"].reshape(mask.shape) * mask, mean.shape)
        value = run(p["value"], x)[..., 0]
        return (mean, log_std, value) if g.bodies else (mean[0], log_std[0], value[0])

    return Network(init, apply, "mlp-aggregation" if aggregate else "mlp-sharing",
                   bodies=g.bodies)


def body_params(params: Params, body: int) -> Params:
    """The layers of body ``body`` of a multi-task MLP's parameters (its per-body leaves cut to
    a body axis of one), for the network of that body alone."""
    def cut(x: jax.Array) -> jax.Array:
        return x[body:body + 1]

    def tower(t: Params) -> Params:
        first = t["input"] if t["input"]["w"].ndim == 2 else jax.tree_util.tree_map(
            cut, t["input"])  # mlp-aggregation's input is shared
        return {"input": first, "hidden": t["hidden"],
                "output": jax.tree_util.tree_map(cut, t["output"])}

    return {"policy": tower(params["policy"]), "log_std": cut(params["log_std"]),
            "value": tower(params["value"])}


def make_bind(g: PaddedGraph, hidden: tuple[int, ...] = (64, 64),
              matmul: Matmul = jnp.matmul) -> Network:
    """MLP-Bind (paper appendix D): an MLP whose weights for joints of one kind are tied.

    Each actuated node's actions come from one MLP of its own observation slice and of the
    body's summary (the mean observation slice of every node kind, zero for a kind the body
    lacks); the MLP's weights are those of the node's kind, so every LeftHip maps
    observation to action through the same weights. The value is an MLP of the summary. No
    weight depends on how many nodes the body has, so the policy runs on a body of any size
    whose kinds it knows (as NerveNet's does), with no messages between the nodes.
    """
    k_obs, n_kinds, slots = g.obs_index.shape[-1], len(g.kinds), g.max_slots
    summary_size = n_kinds * k_obs
    act_mask = g.act_mask.astype(jnp.float32)
    member = jax.nn.one_hot(g.node_kind, n_kinds) * g.node_mask[:, None]  # (N, kinds)
    counts = jnp.maximum(member.sum(0), 1.0)

    def features(obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = obs[..., g.obs_index] * g.obs_mask  # (..., N, K): each node's slice
        per_kind = jnp.einsum("...nk,nc->...ck", x, member) / counts[:, None]
        return x, per_kind.reshape(per_kind.shape[:-2] + (summary_size,))

    def init(key: jax.Array) -> Params:
        k_pi, k_v = jax.random.split(key)
        return {"policy": mlp_init(k_pi, [k_obs + summary_size, *hidden, slots], 0.01, n_kinds),
                "log_std": jnp.zeros(n_kinds),
                "value": mlp_init(k_v, [summary_size, *hidden, 1])}

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        x, summary = features(obs)
        own = x[..., g.act_node, :]  # (..., A, K): one row per action
        z = jnp.concatenate([own, jnp.broadcast_to(summary[..., None, :], own.shape[:-1]
                                                   + (summary_size,))], -1)
        for i, layer in enumerate(p["policy"]):
            z = jnp.einsum("...ai,aio->...ao", z, layer["w"][g.act_kind]) + \
                layer["b"][g.act_kind]
            z = jnp.tanh(z) if i < len(p["policy"]) - 1 else z
        slot = jax.nn.one_hot(g.act_slot, slots, dtype=z.dtype)
        mean = jnp.sum(z * slot, axis=-1) * act_mask
        log_std = jnp.broadcast_to(p["log_std"][g.act_kind] * act_mask, mean.shape)
        return mean, log_std, mlp(p["value"], summary, matmul)[..., 0]

    return Network(init, apply, "mlp-bind")
