"""Moving trained parameters onto another agent of the same family (paper section 5.2.1).

NerveNet and TreeNet weights are shared per node type, edge type and kind, so they carry over
as they are; layers whose size follows the observation or action vector (the MLP's, TreeNet's
output, the MLP value functions) are re-fitted by name-matched rows: ``mlpaa`` copies the
matching rows and columns and zeros the rest, ``mlpp`` re-initialises the input layer.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from nervenet_jax.graph import AgentGraph
from nervenet_jax.models.layers import Params

TRANSFER_MODES = ("mlpaa", "mlpp")


def observation_map(src: AgentGraph, dst: AgentGraph) -> np.ndarray:
    """For each observation entry of ``dst``, the matching entry of ``src`` (or -1).

    Entries match when they belong to the node of the same name at the same position.
    """
    out = -np.ones(dst.observation_size, np.int64)
    src_nodes = {n: i for i, n in enumerate(src.node_names)}
    for j, name in enumerate(dst.node_names):
        i = src_nodes.get(name)
        if i is None or len(src.node_obs[i]) != len(dst.node_obs[j]):
            continue
        out[dst.node_obs[j]] = src.node_obs[i]
    return out


def observation_sources(src: AgentGraph, dst: AgentGraph) -> np.ndarray:
    """For each observation entry of ``dst``, the ``src`` entries it takes its statistics from.

    A ``(dst.observation_size, K)`` index array padded with -1. A node of the same name gives
    its own entry (as ``observation_map``); a node new to ``dst`` (a torso or pod the source
    never had) gives the same slot of every ``src`` node of its kind with as many entries, since
    NerveNet and TreeNet drive it with the weights of that kind; otherwise none.
    """
    exact = observation_map(src, dst)
    by_kind: dict[tuple[str, int], list[int]] = {}
    for i, kind in enumerate(src.node_kinds):
        by_kind.setdefault((kind, len(src.node_obs[i])), []).append(i)
    rows: list[list[int]] = [[int(i)] if i >= 0 else [] for i in exact]
    for j, kind in enumerate(dst.node_kinds):
        obs = dst.node_obs[j]
        if len(obs) == 0 or exact[obs[0]] >= 0:
            continue
        for slot, entry in enumerate(obs):
            rows[entry] = [int(src.node_obs[i][slot])
                           for i in by_kind.get((kind, len(obs)), [])]
    width = max(1, max(len(r) for r in rows))
    return np.array([r + [-1] * (width - len(r)) for r in rows], np.int64).reshape(-1, width)


def action_map(src: AgentGraph, dst: AgentGraph) -> np.ndarray:
    """For each actuator of ``dst``, the actuator of ``src`` on the same-named node (or -1)."""
    src_act = {(src.node_names[n], int(s)): a
               for a, (n, s) in enumerate(zip(src.actuated_nodes, src.actuator_slots))}
    return np.array([src_act.get((dst.node_names[n], int(s)), -1)
                     for n, s in zip(dst.actuated_nodes, dst.actuator_slots)], np.int64)


def _remap(x: jax.Array, index: np.ndarray, axis: int, size: int) -> jax.Array:
    """Rows of ``x`` along ``axis`` picked by ``index`` (-1 -> zeros), padded to ``size``."""
    index = np.concatenate([index, -np.ones(size - len(index), np.int64)])
    valid = index >= 0
    taken = jnp.take(x, np.where(valid, index, 0), axis=axis)
    shape = [1] * x.ndim
    shape[axis] = size
    return taken * jnp.asarray(valid, x.dtype).reshape(shape)


def _fit_leaf(src: jax.Array, template: jax.Array) -> jax.Array:
    """``src`` copied into the overlapping corner of zeros shaped like ``template``."""
    if src.shape == template.shape:
        return src
    if src.ndim != template.ndim:
        raise ValueError(f"cannot fit a parameter of shape {src.shape} into {template.shape}")
    out = jnp.zeros(template.shape, src.dtype)
    idx = tuple(slice(0, min(a, b)) for a, b in zip(src.shape, template.shape))
    return out.at[idx].set(src[idx])


def transfer_params(model: str, params: Params, template: Params, src: AgentGraph,
                    dst: AgentGraph, mode: str = "mlpaa") -> Params:
    """Parameters trained on ``src`` made to drive ``dst`` (``template``: fresh ``dst`` init).

    Shared-weight leaves are kept; observation-sized inputs and action-sized outputs are
    remapped by name; ``mode='mlpp'`` keeps ``template``'s fresh MLP input layers instead.
    """
    if mode not in TRANSFER_MODES:
        raise ValueError(f"unknown transfer mode {mode!r}; choose one of {TRANSFER_MODES}")
    obs_idx, act_idx = observation_map(src, dst), action_map(src, dst)
    n_obs = template_obs_size(model, template)

    def input_layer(layer: Params, fresh: Params) -> Params:
        if mode == "mlpp":
            return fresh
        return {"w": _remap(layer["w"], obs_idx, 0, n_obs), "b": layer["b"]}

    def output_layer(layer: Params, fresh: Params) -> Params:
        n_act = fresh["b"].shape[-1]
        return {"w": _remap(layer["w"], act_idx, 1, n_act), "b": _remap(layer["b"], act_idx, 0,
                                                                         n_act)}

    def mlp_value(p: Params, fresh: Params) -> Params:
        return {"mlp": [input_layer(p["mlp"][0], fresh["mlp"][0]), *p["mlp"][1:]]}

    out = dict(params)
    if model == "mlp":
        policy = params["policy"]
        out["policy"] = [input_layer(policy[0], template["policy"][0]), *policy[1:-1],
                         output_layer(policy[-1], template["policy"][-1])]
        out["log_std"] = _remap(params["log_std"], act_idx, 0, template["log_std"].shape[0])
        out["value"] = [input_layer(params["value"][0], template["value"][0]),
                        *params["value"][1:]]
        return out
    if model == "random":
        return template
    if model == "mlp-bind":  # every weight is a kind's: the same on any body of those kinds
        shapes = jax.tree_util.tree_map(jnp.shape, params)
        if shapes != jax.tree_util.tree_map(jnp.shape, template):
            raise ValueError(f"MLP-Bind from {src.name} cannot drive {dst.name}: their node "
                             "observation slices differ in size")
        return params
    out["gnn"] = jax.tree_util.tree_map(_fit_leaf, params["gnn"], template["gnn"])
    if model == "treenet":
        out["output"] = [*params["output"][:-1],
                         output_layer(params["output"][-1], template["output"][-1])]
    if "mlp" in params["value"]:
        out["value"] = mlp_value(params["value"], template["value"])
    else:
        out["value"] = jax.tree_util.tree_map(_fit_leaf, params["value"], template["value"])
    return out


def template_obs_size(model: str, template: Params) -> int:
    if model == "mlp":
        return int(template["policy"][0]["w"].shape[0])
    value = template.get("value", {})
    if "mlp" in value:
        return int(value["mlp"][0]["w"].shape[0])
    return 0


def pad_params(params: Params, template: Params) -> Params:
    """Every leaf of ``params`` fitted into the shape of ``template``'s (zeros elsewhere)."""
    return jax.tree_util.tree_map(_fit_leaf, params, template)
