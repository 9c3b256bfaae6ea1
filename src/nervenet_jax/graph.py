"""Agent graphs compiled from MuJoCo models, and their padded array form.

``from_mjcf`` works on the compiled ``mujoco.MjModel`` (so includes, defaults and frames of any
MJCF are already resolved) and builds the NerveNet graph of paper section 4.1: one *root* node
(the top body of the agent merged with its motor-less joints), one *joint* node per other joint
(each joint merged with the body that carries it), and one *body* node per body without joints.
Edges follow the kinematic tree in both directions.

``pad`` turns one or more ``AgentGraph``s into a ``PaddedGraph`` of jax arrays of common sizes,
so that one compiled program can drive agents of different sizes.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Sequence
from typing import NamedTuple

import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

NODE_TYPES = ("root", "joint", "body")
EDGE_TYPES = ("root-root", "root-joint", "root-body", "joint-joint", "joint-body", "body-body")
SUPER_KIND = "super"
ROOT_KIND = "root"

_QPOS_SIZE = {mujoco.mjtJoint.mjJNT_FREE: 7, mujoco.mjtJoint.mjJNT_BALL: 4,
              mujoco.mjtJoint.mjJNT_SLIDE: 1, mujoco.mjtJoint.mjJNT_HINGE: 1}
_QVEL_SIZE = {mujoco.mjtJoint.mjJNT_FREE: 6, mujoco.mjtJoint.mjJNT_BALL: 3,
              mujoco.mjtJoint.mjJNT_SLIDE: 1, mujoco.mjtJoint.mjJNT_HINGE: 1}
_JOINT_TRANSMISSIONS = (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT))


class ObsSpec(NamedTuple):
    """Layout of the flat observation: ``[qpos[qpos_skip:], qvel, clip(cfrc_ext)?]``.

    ``cfrc_ext`` (when present) is the 6-vector of every body, the world body included.
    """

    qpos_skip: int = 2
    cfrc_ext: bool = True

    def size(self, model: mujoco.MjModel) -> int:
        """Length of the flat observation of ``model``."""
        return model.nq - self.qpos_skip + model.nv + (6 * model.nbody if self.cfrc_ext else 0)


def edge_type_id(type_a: str, type_b: str) -> int:
    """Index into ``EDGE_TYPES`` of the unordered pair of node types."""
    a, b = sorted((type_a, type_b), key=NODE_TYPES.index)
    return EDGE_TYPES.index(f"{a}-{b}")


def kind_of(name: str) -> str:
    """The size-independent part name: ``lefthip_3`` -> ``lefthip``, ``rot_5`` -> ``rot``."""
    kind = re.sub(r"[_\-]?\d+$", "", name)
    return kind or name


@dataclasses.dataclass(frozen=True)
class AgentGraph:
    """The NerveNet graph of one agent (host-side NumPy arrays; see ``pad`` for jax arrays)."""

    name: str
    node_names: tuple[str, ...]
    node_types: tuple[str, ...]
    node_kinds: tuple[str, ...]
    edges: np.ndarray  # (E, 2) sender, receiver; both directions of every undirected edge
    edge_types: np.ndarray  # (E,) indices into EDGE_TYPES
    edge_up: np.ndarray  # (E,) bool: the sender is the receiver's child (star: a node to super)
    node_obs: tuple[np.ndarray, ...]  # per node: indices into the flat observation
    actuated_nodes: np.ndarray  # (nu,) node of each actuator, in actuator order
    actuator_slots: np.ndarray  # (nu,) index of the actuator among those of its node
    node_joints: tuple[tuple[str, ...], ...]  # joints merged into each node
    observation_size: int
    action_size: int
    star: bool = False

    @property
    def num_nodes(self) -> int:
        return len(self.node_names)

    @property
    def num_edges(self) -> int:
        return int(self.edges.shape[0])

    @property
    def kinds(self) -> tuple[str, ...]:
        """The kinds present, ``root`` (and ``super``) first, then sorted."""
        return _kind_vocabulary([self])

    @property
    def kind_ids(self) -> np.ndarray:
        """Per node, the index of its kind in ``kinds``."""
        vocab = self.kinds
        return np.array([vocab.index(k) for k in self.node_kinds], np.int32)

    @property
    def type_ids(self) -> np.ndarray:
        return np.array([NODE_TYPES.index(t) for t in self.node_types], np.int32)

    @property
    def actuator_kinds(self) -> tuple[str, ...]:
        return tuple(self.node_kinds[n] for n in self.actuated_nodes)

    def to_dict(self) -> dict:
        """A JSON-friendly description."""
        return {
            "name": self.name,
            "num_nodes": self.num_nodes,
            "num_edges": self.num_edges // 2,
            "observation_size": self.observation_size,
            "action_size": self.action_size,
            "star": self.star,
            "kinds": list(self.kinds),
            "nodes": [
                {"index": i, "name": n, "type": t, "kind": k, "joints": list(j),
                 "obs": [int(x) for x in o]}
                for i, (n, t, k, j, o) in enumerate(zip(
                    self.node_names, self.node_types, self.node_kinds, self.node_joints,
                    self.node_obs))
            ],
            "edges": [[int(s), int(r)] for s, r in self.edges if s < r],
            "actuated_nodes": [int(n) for n in self.actuated_nodes],
        }


def load_model(source: str | os.PathLike | mujoco.MjModel) -> mujoco.MjModel:
    """A compiled model from a path, an XML string or an ``MjModel``; ``ValueError`` otherwise."""
    if isinstance(source, mujoco.MjModel):
        return source
    text = str(source)
    if text.lstrip().startswith("<"):
        try:
            return mujoco.MjModel.from_xml_string(text)
        except Exception as err:  # mujoco raises its own error types
            raise ValueError(f"malformed MJCF: {_one_line(err)}") from None
    if not os.path.isfile(text):
        raise ValueError(f"MJCF file not found: {text}")
    try:
        return mujoco.MjModel.from_xml_path(text)
    except Exception as err:
        raise ValueError(f"malformed MJCF file {text}: {_one_line(err)}") from None


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, idx: int, fallback: str) -> str:
    return mujoco.mj_id2name(model, obj, idx) or f"{fallback}{idx}"


def _root_body(model: mujoco.MjModel) -> int:
    """The lowest common ancestor of every body that carries a joint."""
    jointed = [b for b in range(1, model.nbody) if model.body_jntnum[b] > 0]
    chains = []
    for b in jointed:
        chain = [b]
        while chain[-1] != 0:
            chain.append(int(model.body_parentid[chain[-1]]))
        chains.append(chain[::-1])
    root = 0
    for level in zip(*chains):
        if all(x == level[0] for x in level):
            root = level[0]
        else:
            break
    return root


def _in_agent(model: mujoco.MjModel, root: int) -> list[bool]:
    """Bodies in the agent: below the root, and on a branch that carries joints."""
    n = model.nbody
    below_root = [False] * n
    below_root[root] = True
    jointed_above = [False] * n  # some body between root (inclusive) and b carries joints
    jointed_above[root] = root != 0 and model.body_jntnum[root] > 0
    for b in range(root + 1, n):  # bodies are numbered parents first
        p = int(model.body_parentid[b])
        below_root[b] = below_root[p]
        jointed_above[b] = jointed_above[p] or model.body_jntnum[b] > 0
    jointed_below = [model.body_jntnum[b] > 0 for b in range(n)]
    for b in range(n - 1, 0, -1):
        if jointed_below[b]:
            jointed_below[int(model.body_parentid[b])] = True
    return [below_root[b] and (jointed_above[b] or jointed_below[b]) for b in range(n)]


def from_mjcf(
    source: str | os.PathLike | mujoco.MjModel,
    obs_spec: ObsSpec = ObsSpec(),
    star: bool = False,
    name: str | None = None,
) -> AgentGraph:
    """Compile an MJCF (path, XML string or ``MjModel``) into its NerveNet ``AgentGraph``.

    ``star=True`` gives the TreeNet graph: the same nodes plus one super root joined to all.
    ``obs_spec`` says how the flat observation is laid out, so each node can gather its part.
    """
    model = load_model(source)
    if model.nu == 0:
        raise ValueError("the model has no actuators: NerveNet needs at least one motor")
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) not in _JOINT_TRANSMISSIONS:
            raise ValueError(
                f"actuator {_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a, 'actuator')} does not "
                "act on a joint; only joint actuators are supported")
    actuated = {int(model.actuator_trnid[a, 0]) for a in range(model.nu)}
    if obs_spec.qpos_skip < 0 or obs_spec.qpos_skip > model.nq:
        raise ValueError(f"qpos_skip must be in [0, nq={model.nq}], got {obs_spec.qpos_skip}")

    nq_obs = model.nq - obs_spec.qpos_skip
    qvel_offset, cfrc_offset = nq_obs, nq_obs + model.nv

    def joint_obs(j: int) -> list[int]:
        jt = int(model.jnt_type[j])
        qa, va = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
        qpos = [i - obs_spec.qpos_skip for i in range(qa, qa + _QPOS_SIZE[jt])
                if i >= obs_spec.qpos_skip]
        return qpos + [qvel_offset + i for i in range(va, va + _QVEL_SIZE[jt])]

    def body_obs(b: int) -> list[int]:
        return list(range(cfrc_offset + 6 * b, cfrc_offset + 6 * b + 6)) if obs_spec.cfrc_ext \
            else []

    names, types, kinds, joints, obs = [], [], [], [], []
    edges: list[tuple[int, int]] = []

    def add_node(nname: str, ntype: str, kind: str, njoints: list[int], nobs: list[int]) -> int:
        names.append(nname)
        types.append(ntype)
        kinds.append(kind)
        joints.append(tuple(_name(model, mujoco.mjtObj.mjOBJ_JOINT, j, "joint") for j in njoints))
        obs.append(np.array(nobs, np.int32))
        return len(names) - 1

    joint_node: dict[int, int] = {}
    root = _root_body(model)
    root_joints = [j for j in _body_joints(model, root) if j not in actuated] if root else []
    root_obs = [i for j in root_joints for i in joint_obs(j)]
    root_obs = sorted(i for i in root_obs if i < qvel_offset) + \
        sorted(i for i in root_obs if i >= qvel_offset)
    root_node = add_node(_name(model, mujoco.mjtObj.mjOBJ_BODY, root, "body"), "root", ROOT_KIND,
                         root_joints, root_obs + (body_obs(root) if root else []))
    for j in root_joints:
        joint_node[j] = root_node
    rep = {root: root_node}
    in_agent = _in_agent(model, root)
    for b in range(root, model.nbody):
        if not in_agent[b]:
            continue
        body_joints = [j for j in _body_joints(model, b) if j not in joint_node]
        attach = rep[root] if b == root else rep[int(model.body_parentid[b])]
        if not body_joints and b != root:
            node = add_node(_name(model, mujoco.mjtObj.mjOBJ_BODY, b, "body"), "body",
                            kind_of(_name(model, mujoco.mjtObj.mjOBJ_BODY, b, "body")), [],
                            body_obs(b))
            edges.append((attach, node))
            rep[b] = node
            continue
        prev = attach
        for k, j in enumerate(body_joints):
            jname = _name(model, mujoco.mjtObj.mjOBJ_JOINT, j, "joint")
            node = add_node(jname, "joint", kind_of(jname), [j], joint_obs(j) + body_obs(b))
            joint_node[j] = node
            edges.append((prev, node))
            prev = node
            if k == 0 and b != root:
                rep[b] = node

    if star:
        super_node = add_node(SUPER_KIND, "root", SUPER_KIND, [], [])
        edges = [(super_node, n) for n in range(super_node)]

    edge_arr = np.array([e for s, r in edges for e in ((s, r), (r, s))], np.int32).reshape(-1, 2)
    edge_types = np.array([edge_type_id(types[s], types[r]) for s, r in edge_arr], np.int32)
    edge_up = np.tile(np.array([False, True]), len(edges))  # (parent, child), then (child, parent)
    act_nodes = np.array([joint_node[int(model.actuator_trnid[a, 0])] for a in range(model.nu)],
                         np.int32)
    slots = np.zeros(model.nu, np.int32)
    for a in range(model.nu):
        slots[a] = int(np.sum(act_nodes[:a] == act_nodes[a]))
    return AgentGraph(
        name=name or _model_name(model),
        node_names=tuple(names),
        node_types=tuple(types),
        node_kinds=tuple(kinds),
        edges=edge_arr,
        edge_types=edge_types,
        edge_up=edge_up,
        node_obs=tuple(obs),
        actuated_nodes=act_nodes,
        actuator_slots=slots,
        node_joints=tuple(joints),
        observation_size=obs_spec.size(model),
        action_size=int(model.nu),
        star=star,
    )


def _body_joints(model: mujoco.MjModel, body: int) -> list[int]:
    start, num = int(model.body_jntadr[body]), int(model.body_jntnum[body])
    return list(range(start, start + num)) if num > 0 else []


def _model_name(model: mujoco.MjModel) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MODEL, 0) or "model"


def _kind_vocabulary(graphs: Sequence[AgentGraph]) -> tuple[str, ...]:
    found = {k for g in graphs for k in g.node_kinds}
    head = [k for k in (ROOT_KIND, SUPER_KIND) if k in found]
    return tuple(head + sorted(found - set(head)))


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

    def message_type(self, directed: bool | Sequence[str] = False) -> np.ndarray:
        """(..., E) host-side index of each edge's message function: ``edge_type``, plus
        ``len(EDGE_TYPES)`` where ``message_up(directed)`` gives the message its own
        up-the-tree function."""
        types = np.asarray(self.edge_type)
        return types + len(EDGE_TYPES) * self.message_up(directed) if directed else types

    def adjacency(self, directed: bool | Sequence[str] = False) -> jnp.ndarray:
        """Dense (..., message type, receiver, sender) 0/1 adjacency of the unmasked edges,
        over the types of ``message_type(directed)``."""
        n, t = self.num_nodes, len(EDGE_TYPES) * (2 if directed else 1)
        onehot_t = (jnp.eye(t, dtype=jnp.float32)[self.message_type(directed)]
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
    vocab = tuple(kinds) if kinds is not None else _kind_vocabulary(gs)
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
