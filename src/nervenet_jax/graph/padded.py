"""Agent graphs as padded jax arrays: ``pad`` turns one or more ``AgentGraph``s into a
``PaddedGraph`` of common sizes, so that one compiled program can drive agents of different
sizes (padding nodes, edges, observation slots and actions are masked out everywhere)."""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np
from flax import struct

from nervenet_jax.graph.agent import EDGE_TYPES, AgentGraph, kind_vocabulary


def message_functions(directed: bool, typed: bool = True) -> int:
    """How many message functions a graph network has: one per edge type (or one in all when
    not ``typed``), twice that with a direction."""
    return (len(EDGE_TYPES) if typed else 1) * (2 if directed else 1)


@struct.dataclass
class PaddedGraph:
    """One or more agent graphs padded to common sizes (leading axis G when batched).

    Padding nodes, edges, observation slots and actions are masked out everywhere, so a model
    computed on a padded graph gives the same result as on the unpadded one.
    """

    node_mask: jnp.ndarray  # (..., N) bool
    node_type: jnp.ndarray  # (..., N) int32, into NODE_TYPES
    node_kind: jnp.ndarray  # (..., N) int32, into kinds
    senders: jnp.ndarray  # (..., E) int32
    receivers: jnp.ndarray  # (..., E) int32
    edge_mask: jnp.ndarray  # (..., E) bool
    edge_type: jnp.ndarray  # (..., E) int32, into EDGE_TYPES
    edge_up: jnp.ndarray  # (..., E) bool, the sender is the receiver's child
    obs_index: jnp.ndarray  # (..., N, K) int32, into the (padded) flat observation
    obs_mask: jnp.ndarray  # (..., N, K) bool
    act_node: jnp.ndarray  # (..., A) int32, node of each action
    act_slot: jnp.ndarray  # (..., A) int32, output slot of the action at its node
    act_kind: jnp.ndarray  # (..., A) int32, kind of the action's node
    act_mask: jnp.ndarray  # (..., A) bool
    kinds: tuple[str, ...] = struct.field(pytree_node=False, default=())
    observation_size: int = struct.field(pytree_node=False, default=0)

    @property
    def bodies(self) -> int:
        """How many graphs a batched ``PaddedGraph`` holds; 0 for a single graph."""
        return int(self.node_mask.shape[0]) if self.node_mask.ndim == 2 else 0

    @property
    def num_nodes(self) -> int:
        return int(self.node_mask.shape[-1])

    @property
    def num_actions(self) -> int:
        return int(self.act_mask.shape[-1])

    @property
    def max_slots(self) -> int:
        return int(np.max(np.asarray(self.act_slot))) + 1 if self.act_slot.size else 1

    def message_up(self, directed: bool | Sequence[str] = False) -> np.ndarray:
        """(..., E) host-side bool: whether the edge's message has an up-the-tree function of
        its own. ``True``: every message up the tree (child to parent); a sequence of kinds:
        those sent by a child of one of these kinds (a kind missing from ``kinds`` raises
        ``ValueError``); ``False``: none."""
        up = np.asarray(self.edge_up)
        if isinstance(directed, bool):
            return up & directed
        unknown = sorted(set(directed) - set(self.kinds))
        if unknown:
            raise ValueError(f"directed kinds {unknown} are not node kinds of this graph "
                             f"{list(self.kinds)}; name kinds the body has")
        ids = [self.kinds.index(k) for k in directed]
        sender_kind = np.take_along_axis(np.asarray(self.node_kind), np.asarray(self.senders), -1)
        return up & np.isin(sender_kind, ids)

    def message_type(self, directed: bool | Sequence[str] = False,
                     typed: bool = True) -> np.ndarray:
        """(..., E) host-side index of each edge's message function: ``edge_type`` (0 for every
        edge when not ``typed``: one function for all edge types), plus the number of those
        functions where ``message_up(directed)`` gives the message its own up-the-tree one."""
        types = np.asarray(self.edge_type) if typed else np.zeros_like(self.edge_type)
        if not directed:
            return types
        return types + message_functions(False, typed) * self.message_up(directed)

    def adjacency(self, directed: bool | Sequence[str] = False,
                  typed: bool = True) -> jnp.ndarray:
        """Dense (..., message function, receiver, sender) 0/1 adjacency of the unmasked edges,
        over the functions of ``message_type(directed, typed)``."""
        n, t = self.num_nodes, message_functions(bool(directed), typed)
        onehot_t = (jnp.eye(t, dtype=jnp.float32)[self.message_type(directed, typed)]
                    * self.edge_mask[..., None])
        recv = jnp.eye(n, dtype=jnp.float32)[self.receivers]
        send = jnp.eye(n, dtype=jnp.float32)[self.senders]
        return jnp.einsum("...et,...er,...es->...trs", onehot_t, recv, send)

    def index(self, i: int) -> PaddedGraph:
        """Graph ``i`` of a batched ``PaddedGraph``."""
        import jax

        return jax.tree_util.tree_map(lambda x: x[i], self)


def pad(
    graphs: AgentGraph | Sequence[AgentGraph],
    num_nodes: int | None = None,
    num_edges: int | None = None,
    obs_per_node: int | None = None,
    num_actions: int | None = None,
    observation_size: int | None = None,
    kinds: Sequence[str] | None = None,
) -> PaddedGraph:
    """Pad graphs to common sizes (the largest among them unless given) as jax arrays.

    A single ``AgentGraph`` gives an unbatched ``PaddedGraph``; a sequence gives a leading axis.
    ``kinds`` fixes the kind vocabulary (e.g. the one a checkpoint was trained with); a kind
    missing from it raises ``ValueError``.
    """
    single = isinstance(graphs, AgentGraph)
    gs = [graphs] if single else list(graphs)
    if not gs:
        raise ValueError("pad needs at least one graph")
    vocab = tuple(kinds) if kinds is not None else kind_vocabulary(gs)
    for g in gs:
        missing = sorted(set(g.node_kinds) - set(vocab))
        if missing:
            raise ValueError(f"graph {g.name} has node kinds {missing} not in the vocabulary "
                             f"{list(vocab)}; train on an agent of the same family")

    def need(given: int | None, actual: int, what: str) -> int:
        if given is None:
            return actual
        if given < actual:
            raise ValueError(f"cannot pad to {given} {what}: a graph has {actual}")
        return given

    n = need(num_nodes, max(g.num_nodes for g in gs), "nodes")
    e = need(num_edges, max(g.num_edges for g in gs), "edges")
    k = need(obs_per_node, max(max((len(o) for o in g.node_obs), default=0) for g in gs),
             "observations per node")
    k = max(k, 1)
    a = need(num_actions, max(g.action_size for g in gs), "actions")
    o = need(observation_size, max(g.observation_size for g in gs), "observation entries")

    def one(g: AgentGraph) -> dict[str, np.ndarray]:
        out = {
            "node_mask": np.zeros(n, bool), "node_type": np.zeros(n, np.int32),
            "node_kind": np.zeros(n, np.int32), "senders": np.zeros(e, np.int32),
            "receivers": np.zeros(e, np.int32), "edge_mask": np.zeros(e, bool),
            "edge_type": np.zeros(e, np.int32), "edge_up": np.zeros(e, bool),
            "obs_index": np.zeros((n, k), np.int32),
            "obs_mask": np.zeros((n, k), bool), "act_node": np.zeros(a, np.int32),
            "act_slot": np.zeros(a, np.int32), "act_kind": np.zeros(a, np.int32),
            "act_mask": np.zeros(a, bool),
        }
        nn, ne, na = g.num_nodes, g.num_edges, g.action_size
        out["node_mask"][:nn] = True
        out["node_type"][:nn] = g.type_ids
        kind_ids = np.array([vocab.index(x) for x in g.node_kinds], np.int32)
        out["node_kind"][:nn] = kind_ids
        out["senders"][:ne] = g.edges[:, 0]
        out["receivers"][:ne] = g.edges[:, 1]
        out["edge_mask"][:ne] = True
        out["edge_type"][:ne] = g.edge_types
        out["edge_up"][:ne] = g.edge_up
        for i, idx in enumerate(g.node_obs):
            out["obs_index"][i, : len(idx)] = idx
            out["obs_mask"][i, : len(idx)] = True
        out["act_node"][:na] = g.actuated_nodes
        out["act_slot"][:na] = g.actuator_slots
        out["act_kind"][:na] = kind_ids[g.actuated_nodes]
        out["act_mask"][:na] = True
        return out

    parts = [one(g) for g in gs]
    arrays = {key: np.stack([p[key] for p in parts]) for key in parts[0]}
    if single:
        arrays = {key: v[0] for key, v in arrays.items()}
    return PaddedGraph(**{key: jnp.asarray(v) for key, v in arrays.items()}, kinds=vocab,
                       observation_size=o)


def union(g: PaddedGraph) -> PaddedGraph:
    """The B graphs of a batched ``PaddedGraph`` as one unbatched graph of B disjoint parts.

    Graph ``b``'s nodes, edges and actions come ``b``-th (B * N nodes, B * E edges, B * A
    actions) and its observation entries are entries ``b * O .. (b + 1) * O - 1`` of a flat
    observation of B * O entries (``union_observation``). Message passing on the union gives
    each part the node states it gets alone, so one network pass serves every body.
    """
    if g.node_mask.ndim != 2:
        raise ValueError("union takes a batched PaddedGraph (pad a list of graphs)")
    b, n, o = g.node_mask.shape[0], g.num_nodes, g.observation_size
    node_off = (jnp.arange(b, dtype=jnp.int32) * n)[:, None]
    obs_off = (jnp.arange(b, dtype=jnp.int32) * o)[:, None, None]

    def flat(x: jnp.ndarray) -> jnp.ndarray:
        return x.reshape((-1,) + x.shape[2:])

    return PaddedGraph(
        node_mask=flat(g.node_mask), node_type=flat(g.node_type), node_kind=flat(g.node_kind),
        senders=flat(g.senders + node_off), receivers=flat(g.receivers + node_off),
        edge_mask=flat(g.edge_mask), edge_type=flat(g.edge_type), edge_up=flat(g.edge_up),
        obs_index=flat(g.obs_index + obs_off), obs_mask=flat(g.obs_mask),
        act_node=flat(g.act_node + node_off), act_slot=flat(g.act_slot),
        act_kind=flat(g.act_kind), act_mask=flat(g.act_mask), kinds=g.kinds,
        observation_size=b * o)


def union_observation(obs: jnp.ndarray) -> jnp.ndarray:
    """Per-body observations ``(B, ..., O)`` as the union graph's ``(..., B * O)``."""
    moved = jnp.moveaxis(obs, 0, -2)
    return moved.reshape(moved.shape[:-2] + (-1,))


def split_states(h: jnp.ndarray, bodies: int) -> jnp.ndarray:
    """The union graph's node states ``(..., B * N, H)`` as ``(B, ..., N, H)``."""
    h = h.reshape(h.shape[:-2] + (bodies, -1, h.shape[-1]))
    return jnp.moveaxis(h, -3, 0)


def observation_groups(graph: AgentGraph, size: int | None = None) -> np.ndarray:
    """A group id per observation entry (``size`` of them, padding included): the same slot of
    every node of one kind with as many entries shares a group; any other entry is alone."""
    size = graph.observation_size if size is None else size
    groups = -np.ones(size, np.int64)
    keys: dict[tuple[str, int, int], int] = {}
    for kind, obs in zip(graph.node_kinds, graph.node_obs):
        for slot, entry in enumerate(obs):
            groups[entry] = keys.setdefault((kind, len(obs), slot), len(keys))
    alone = groups < 0
    groups[alone] = len(keys) + np.arange(int(alone.sum()))
    return groups


def pad_observation(obs: jnp.ndarray, size: int) -> jnp.ndarray:
    """Zero-pad the last axis of a flat observation to ``size`` entries."""
    extra = size - obs.shape[-1]
    if extra < 0:
        raise ValueError(f"observation of {obs.shape[-1]} entries exceeds the padded size {size}")
    return jnp.pad(obs, [(0, 0)] * (obs.ndim - 1) + [(0, extra)]) if extra else obs
