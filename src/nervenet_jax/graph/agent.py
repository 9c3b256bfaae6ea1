"""Agent graphs compiled from MuJoCo models, and their padded array form.

``from_mjcf`` works on the compiled ``mujoco.MjModel`` (so includes, defaults and frames of any
MJCF are already resolved) and builds the NerveNet graph of paper section 4.1: one *root* node
(the top body of the agent merged with its motor-less joints), one *joint* node per other joint
(each joint merged with the body that carries it), and one *body* node per body without joints.
Edges follow the kinematic tree in both directions.

``graph.padded.pad`` turns one or more of them into the arrays a network computes on.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Sequence
from typing import NamedTuple

import mujoco
import numpy as np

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

    ``cfrc_ext`` (when present) is the 6-vector of every body, the world body included unless
    ``cfrc_world`` is False (Gymnasium's Ant leaves it out).
    """

    qpos_skip: int = 2
    cfrc_ext: bool = True
    cfrc_world: bool = True

    @property
    def first_cfrc_body(self) -> int:
        """The body whose contact forces come first in the observation."""
        return 0 if self.cfrc_world else 1

    def size(self, model: mujoco.MjModel) -> int:
        """Length of the flat observation of ``model``."""
        bodies = model.nbody - self.first_cfrc_body
        return model.nq - self.qpos_skip + model.nv + (6 * bodies if self.cfrc_ext else 0)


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
        return kind_vocabulary([self])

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


def root_body(model: mujoco.MjModel) -> int:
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
    act_joint = [actuator_joint(model, a) for a in range(model.nu)]
    actuated = set(act_joint)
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
        at = cfrc_offset + 6 * (b - obs_spec.first_cfrc_body)
        return list(range(at, at + 6)) if obs_spec.cfrc_ext and b >= obs_spec.first_cfrc_body \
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
    root = root_body(model)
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
    act_nodes = np.array([joint_node[j] for j in act_joint], np.int32)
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


def actuator_joint(model: mujoco.MjModel, a: int) -> int:
    """The joint whose node drives actuator ``a``: its own joint; for a tendon, the joint the
    tendon moves most (the largest coefficient of a fixed tendon; for a spatial tendon, the
    nearest joint above the deepest body it passes); for a site or body transmission, the
    nearest joint above that body. Each action stays at a joint node, so the graph keeps its
    three node types and a policy moves to bodies driven otherwise."""
    trn, target = int(model.actuator_trntype[a]), int(model.actuator_trnid[a, 0])
    label = _name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a, "actuator")
    if trn in _JOINT_TRANSMISSIONS:
        return target
    if trn == int(mujoco.mjtTrn.mjTRN_TENDON):
        adr, num = int(model.tendon_adr[target]), int(model.tendon_num[target])
        wraps = [(int(model.wrap_type[w]), int(model.wrap_objid[w]), float(model.wrap_prm[w]))
                 for w in range(adr, adr + num)]
        coupled = [(abs(c), -i, obj) for i, (t, obj, c) in enumerate(wraps)
                   if t == int(mujoco.mjtWrap.mjWRAP_JOINT)]
        if coupled:
            return max(coupled)[2]
        bodies = [int(model.site_bodyid[obj]) if t == int(mujoco.mjtWrap.mjWRAP_SITE)
                  else int(model.geom_bodyid[obj]) for t, obj, _ in wraps
                  if t in (int(mujoco.mjtWrap.mjWRAP_SITE), int(mujoco.mjtWrap.mjWRAP_SPHERE),
                           int(mujoco.mjtWrap.mjWRAP_CYLINDER))]
        what = f"tendon {_name(model, mujoco.mjtObj.mjOBJ_TENDON, target, 'tendon')}"
    elif trn in (int(mujoco.mjtTrn.mjTRN_SITE), int(mujoco.mjtTrn.mjTRN_SLIDERCRANK)):
        bodies = [int(model.site_bodyid[target])]
        what = f"site {_name(model, mujoco.mjtObj.mjOBJ_SITE, target, 'site')}"
    elif trn == int(mujoco.mjtTrn.mjTRN_BODY):
        bodies, what = [target], f"body {_name(model, mujoco.mjtObj.mjOBJ_BODY, target, 'body')}"
    else:
        raise ValueError(f"actuator {label} has a transmission this graph cannot place "
                         f"(type {trn}); drive a joint, tendon, site or body instead")
    depth = _depths(model)
    for body in sorted(bodies, key=lambda b: -depth[b]):
        while body > 0:
            joints = _body_joints(model, body)
            if joints:
                return joints[0]
            body = int(model.body_parentid[body])
    raise ValueError(f"actuator {label} acts on {what}, which moves no joint: attach it to a "
                     "body below a joint, or drive the joint itself")


def _depths(model: mujoco.MjModel) -> np.ndarray:
    depth = np.zeros(model.nbody, int)
    for b in range(1, model.nbody):
        depth[b] = depth[model.body_parentid[b]] + 1
    return depth


def _body_joints(model: mujoco.MjModel, body: int) -> list[int]:
    start, num = int(model.body_jntadr[body]), int(model.body_jntnum[body])
    return list(range(start, start + num)) if num > 0 else []


def _model_name(model: mujoco.MjModel) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MODEL, 0) or "model"


def kind_vocabulary(graphs: Sequence[AgentGraph]) -> tuple[str, ...]:
    found = {k for g in graphs for k in g.node_kinds}
    head = [k for k in (ROOT_KIND, SUPER_KIND) if k in found]
    return tuple(head + sorted(found - set(head)))
