"""One actor-critic for several bodies: the graph networks on the union of their padded
graphs (``graph.union``), so one pass of message passing computes every body's node states,
and the heads vmapped over the bodies. ``apply(params, obs)`` takes ``(B, ..., O)``: each
body's observations, padded to the common size O, and gives each body's actions and values."""

from __future__ import annotations

import jax

from nervenet_jax import graph as graph_lib
from nervenet_jax.graph import PaddedGraph
from nervenet_jax.models.layers import Network, Params
from nervenet_jax.models.nervenet import Core, GraphParts


def multi_graph_network(parts: GraphParts, g: PaddedGraph, net, core: Core,
                        model: str) -> Network:
    """The actor-critic of ``parts`` over the B bodies of the batched graph ``g``."""
    bodies, u = g.bodies, graph_lib.union(g)

    def states(p: Params, flat: jax.Array) -> jax.Array:
        return graph_lib.split_states(core(p, u, flat, net), bodies)

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        if obs.shape[0] != bodies:
            raise ValueError(f"observations of {obs.shape[0]} bodies for a network of {bodies}")
        flat = graph_lib.union_observation(obs)
        h = states(p["gnn"], flat)
        hv = {"mlp": None, "shared": h}.get(net.value)
        if net.value == "gnn":
            hv = states(p["value"]["gnn"], flat)
        return jax.vmap(parts.heads, in_axes=(None, 0, 0, 0, 0))(p, g, obs, h, hv)

    return Network(parts.init, apply, model, bodies=bodies)
