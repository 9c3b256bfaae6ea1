"""Figure 5.1's standard tasks as Gymnasium's v5 environments define them: the same MJCF (read
from the installed ``gymnasium`` package), frame skip, observation, reward terms, termination
and reset noise, on MJX and C MuJoCo (``tests/test_gym_tasks.py`` steps them beside
Gymnasium's own envs from the same state).

Actions are in [-1, 1] as for every env here and map onto each actuator's control range, so
InvertedPendulum's action a is Gymnasium's 3a (its ctrlrange is [-3, 3]).

Reacher and InvertedDoublePendulum observe more than per-joint slices of ``qpos`` and ``qvel``
(angles as cosines and sines, the fingertip's offset from the target, a constraint force):
``GymSpec.nodes`` gives each graph node its entries of that observation by name.
``InvertedPendulumPaper`` is the paper's InvertedPendulum (section 5.1): Gymnasium's task with
InvertedDoublePendulum's kind of penalties, the cart's distance from the centre (0.01 x^2) and
the pole's angular velocity (1e-3 qvel^2), subtracted every step.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from nervenet_jax.envs.base import MjxEnv
from nervenet_jax.graph import AgentGraph, ObsSpec


class GymSpec(NamedTuple):
    """One task: its Gymnasium v5 file and settings."""

    xml: str
    frame_skip: int
    obs: ObsSpec
    ctrl_cost: float = 0.0
    healthy_reward: float = 0.0
    contact_cost: float = 0.0
    noise: float = 0.1
    qvel_noise: float | None = None  # (default: noise)
    normal_qvel: bool = False  # qvel noise scale * N(0, 1) instead of uniform
    clip_qvel: float | None = None
    health: str = "none"  # "none", "hopper", "walker", "ant", "pendulum", "double_pendulum"
    x_body: int | None = None  # progress along x: this body's xpos (else qpos[0])
    observation: str = "slices"  # "slices" (ObsSpec's layout), "reacher", "double_pendulum"
    nodes: tuple[tuple[str, tuple[int, ...]], ...] = ()  # node name -> observation entries
    max_steps: int = 1000  # Gymnasium's registered episode limit
    cart_costs: bool = False  # the paper's InvertedPendulum: cart distance and pole velocity


SPECS = {
    "HalfCheetah": GymSpec("half_cheetah.xml", 5, ObsSpec(1, False), ctrl_cost=0.1,
                           normal_qvel=True),
    "Hopper": GymSpec("hopper.xml", 4, ObsSpec(1, False), ctrl_cost=1e-3, healthy_reward=1.0,
                      noise=5e-3, clip_qvel=10.0, health="hopper"),
    "Walker2d": GymSpec("walker2d_v5.xml", 4, ObsSpec(1, False), ctrl_cost=1e-3,
                        healthy_reward=1.0, noise=5e-3, clip_qvel=10.0, health="walker"),
    "Swimmer": GymSpec("swimmer.xml", 4, ObsSpec(2, False), ctrl_cost=1e-4),
    "Ant": GymSpec("ant.xml", 5, ObsSpec(2, True, cfrc_world=False), ctrl_cost=0.5,
                   healthy_reward=1.0, contact_cost=5e-4, normal_qvel=True, health="ant",
                   x_body=1),
    "InvertedPendulum": GymSpec("inverted_pendulum.xml", 2, ObsSpec(0, False), noise=0.01,
                                health="pendulum"),
    # The paper's (section 5.1): v5's task less 0.01 x_cart^2 and 1e-3 qvel_pole^2 per step,
    # the penalties of InvertedDoublePendulum
    "InvertedPendulumPaper": GymSpec("inverted_pendulum.xml", 2, ObsSpec(0, False),
                                     noise=0.01, health="pendulum", cart_costs=True),
    # [cos q0, cos q1, sin q0, sin q1, target x, y, qvel0, qvel1, (fingertip - target) x, y]
    "Reacher": GymSpec("reacher.xml", 2, ObsSpec(0, False), ctrl_cost=1.0, qvel_noise=5e-3,
                       observation="reacher",
                       nodes=(("joint0", (0, 2, 6)), ("joint1", (1, 3, 7)),
                              ("fingertip", (8, 9)), ("target_x", (4,)), ("target_y", (5,))),
                       max_steps=50),
    # [cart x, sin q1, sin q2, cos q1, cos q2, clip(qvel) x3, clip(qfrc_constraint[0])]
    "InvertedDoublePendulum": GymSpec(
        "inverted_double_pendulum.xml", 5, ObsSpec(0, False), healthy_reward=10.0,
        normal_qvel=True, health="double_pendulum", observation="double_pendulum",
        nodes=(("slider", (0, 5, 8)), ("hinge", (1, 3, 6)), ("hinge2", (2, 4, 7)))),
}

OBSERVATION_SIZES = {"reacher": 10, "double_pendulum": 9}


def assets_dir() -> Path:
    """The MJCF folder of the installed ``gymnasium``; ``ValueError`` saying how to get it."""
    try:
        import gymnasium
    except ImportError:
        raise ValueError("the Gymnasium tasks read their models from the gymnasium package: "
                         "pip install gymnasium") from None
    return Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets"


def load(name: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(assets_dir() / SPECS[name].xml))


def task_graph(name: str, graph: AgentGraph) -> AgentGraph:
    """``graph`` (built for ``ObsSpec``'s slices) with each node's entries of the task's own
    observation, where ``SPECS[name].nodes`` names them; other nodes observe nothing."""
    spec = SPECS[name]
    if spec.observation == "slices":
        return graph
    where = dict(spec.nodes)
    unknown = sorted(set(where) - set(graph.node_names))
    if unknown:
        raise ValueError(f"{name}: the model has no nodes {unknown} for its observation")
    obs = tuple(np.asarray(where.get(n, ()), np.int32) for n in graph.node_names)
    return dataclasses.replace(graph, node_obs=obs,
                               observation_size=OBSERVATION_SIZES[spec.observation])


@dataclasses.dataclass(frozen=True, eq=False)
class GymTask(MjxEnv):
    """One task of ``SPECS`` (Gymnasium v5's defaults)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "graph", task_graph(self.name, self.graph))
        m = self.mj_model
        limited = np.asarray(m.actuator_ctrllimited, bool)
        object.__setattr__(self, "ctrl_low", np.where(limited, m.actuator_ctrlrange[:, 0],
                                                      -1.0).astype(np.float32))
        object.__setattr__(self, "ctrl_high", np.where(limited, m.actuator_ctrlrange[:, 1],
                                                       1.0).astype(np.float32))

    ctrl_low: np.ndarray = dataclasses.field(init=False, default=None, repr=False)
    ctrl_high: np.ndarray = dataclasses.field(init=False, default=None, repr=False)

    @property
    def spec(self) -> GymSpec:
        return SPECS[self.name]

    @property
    def observation_size(self) -> int:
        return self.graph.observation_size

    def ctrl_of(self, action):
        return self.ctrl_low + (action + 1.0) * 0.5 * (self.ctrl_high - self.ctrl_low)

    @property
    def reads_contact_forces(self) -> bool:
        return bool(self.spec.obs.cfrc_ext or self.spec.contact_cost)

    def _cfrc(self, data) -> jax.Array:
        return jnp.clip(data._impl.cfrc_ext[1:], -1.0, 1.0)

    def _obs(self, data) -> jax.Array:
        kind = self.spec.observation
        if kind == "reacher":
            theta = data.qpos[:2]
            return jnp.concatenate([jnp.cos(theta), jnp.sin(theta), data.qpos[2:], data.qvel[:2],
                                    self._fingertip_offset(data)[:2]])
        if kind == "double_pendulum":
            return jnp.concatenate([data.qpos[:1], jnp.sin(data.qpos[1:]), jnp.cos(data.qpos[1:]),
                                    jnp.clip(data.qvel, -10.0, 10.0),
                                    jnp.clip(data.qfrc_constraint, -10.0, 10.0)[:1]])
        qvel = data.qvel if self.spec.clip_qvel is None else jnp.clip(
            data.qvel, -self.spec.clip_qvel, self.spec.clip_qvel)
        parts = [data.qpos[self.spec.obs.qpos_skip:], qvel]
        if self.spec.obs.cfrc_ext:
            parts.append(self._cfrc(data).ravel())
        return jnp.concatenate(parts)

    def _fingertip_offset(self, data) -> jax.Array:
        """Reacher: the fingertip's position less the target's (body frames, as Gymnasium's
        ``get_body_com``)."""
        m = self.mj_model
        tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "fingertip")
        target = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target")
        return data.xpos[tip] - data.xpos[target]

    def _x_progress(self, data) -> jax.Array:
        return data.qpos[0] if self.spec.x_body is None else data.xpos[self.spec.x_body, 0]

    def _healthy(self, data) -> jax.Array:
        q, state = data.qpos, jnp.concatenate([data.qpos, data.qvel])
        kind = self.spec.health
        if kind == "hopper":
            return (jnp.all(jnp.abs(state[2:]) < 100.0) & (q[1] > 0.7)
                    & (q[2] > -0.2) & (q[2] < 0.2))
        if kind == "walker":
            return (q[1] > 0.8) & (q[1] < 2.0) & (q[2] > -1.0) & (q[2] < 1.0)
        if kind == "ant":
            return jnp.all(jnp.isfinite(state)) & (q[2] >= 0.2) & (q[2] <= 1.0)
        if kind == "pendulum":
            return jnp.all(jnp.isfinite(state)) & (jnp.abs(q[1]) <= 0.2)
        if kind == "double_pendulum":  # the tip above 1
            return data.site_xpos[0, 2] > 1.0
        return jnp.ones((), bool)

    def _reward(self, data, action, x_before, x_after):
        s = self.spec
        ctrl = self.ctrl_of(action)
        if s.health == "pendulum":  # 1 while the pole stays up
            alive = self._healthy(data).astype(jnp.float32)
            costs = 0.01 * data.qpos[0] ** 2 + 1e-3 * data.qvel[1] ** 2 if s.cart_costs \
                else jnp.zeros(())
            return alive - costs, {"forward_reward": alive, "ctrl_cost": costs,
                                   "contact_cost": jnp.zeros(())}
        none = jnp.zeros(())
        if s.observation == "reacher":  # the fingertip's distance to the target, the effort
            dist = -jnp.linalg.norm(self._fingertip_offset(data))
            ctrl_cost = s.ctrl_cost * jnp.sum(jnp.square(ctrl))
            return dist - ctrl_cost, {"forward_reward": dist, "ctrl_cost": ctrl_cost,
                                      "contact_cost": none}
        if s.health == "double_pendulum":  # upright, centred and still
            x, y = data.site_xpos[0, 0], data.site_xpos[0, 2]
            alive = s.healthy_reward * self._healthy(data).astype(jnp.float32)
            penalty = 0.01 * x ** 2 + (y - 2.0) ** 2 + 1e-3 * data.qvel[1] ** 2 \
                + 5e-3 * data.qvel[2] ** 2
            return alive - penalty, {"forward_reward": alive, "ctrl_cost": penalty,
                                     "contact_cost": none}
        forward = (x_after - x_before) / self.dt
        ctrl_cost = s.ctrl_cost * jnp.sum(jnp.square(ctrl))
        contact = s.contact_cost * jnp.sum(jnp.square(self._cfrc(data))) if s.contact_cost \
            else jnp.zeros(())
        alive = s.healthy_reward * self._healthy(data).astype(jnp.float32)
        return forward + alive - ctrl_cost - contact, {
            "forward_reward": forward, "ctrl_cost": ctrl_cost, "contact_cost": contact}

    def _terminated(self, data) -> jax.Array:
        if self.spec.health == "none":
            return jnp.zeros((), bool)
        return ~self._healthy(data)

    def sample_initial(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        k1, k2 = jax.random.split(key)
        m, eps = self.mj_model, self.spec.noise
        qpos = jnp.asarray(m.qpos0, jnp.float32) + jax.random.uniform(
            k1, (m.nq,), minval=-eps, maxval=eps)
        eps = eps if self.spec.qvel_noise is None else self.spec.qvel_noise
        if self.spec.normal_qvel:
            qvel = eps * jax.random.normal(k2, (m.nv,))
        else:
            qvel = jax.random.uniform(k2, (m.nv,), minval=-eps, maxval=eps)
        if self.spec.observation == "reacher":  # a goal uniform in the disc of radius 0.2
            k_r, k_a = jax.random.split(jax.random.fold_in(key, 1))
            r = 0.2 * jnp.sqrt(jax.random.uniform(k_r, ()))
            a = jax.random.uniform(k_a, (), minval=0.0, maxval=2 * jnp.pi)
            qpos = qpos.at[-2:].set(jnp.stack([r * jnp.cos(a), r * jnp.sin(a)]))
            qvel = qvel.at[-2:].set(0.0)
        return qpos, qvel
