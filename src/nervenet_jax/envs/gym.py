"""Figure 5.1's standard tasks as Gymnasium's v5 environments define them: the same MJCF (read
from the installed ``gymnasium`` package), frame skip, observation, reward terms, termination
and reset noise, on MJX and C MuJoCo (``tests/test_gym_tasks.py`` steps them beside
Gymnasium's own envs from the same state).

Actions are in [-1, 1] as for every env here and map onto each actuator's control range, so
InvertedPendulum's action a is Gymnasium's 3a (its ctrlrange is [-3, 3]).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from nervenet_jax.envs.base import MjxEnv
from nervenet_jax.graph import ObsSpec


class GymSpec(NamedTuple):
    """One task: its Gymnasium v5 file and settings."""

    xml: str
    frame_skip: int
    obs: ObsSpec
    ctrl_cost: float = 0.0
    healthy_reward: float = 0.0
    contact_cost: float = 0.0
    noise: float = 0.1
    normal_qvel: bool = False  # qvel noise scale * N(0, 1) instead of uniform
    clip_qvel: float | None = None
    health: str = "none"  # "none", "hopper", "walker", "ant", "pendulum"
    x_body: int | None = None  # progress along x: this body's xpos (else qpos[0])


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
}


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


@dataclasses.dataclass(frozen=True, eq=False)
class GymTask(MjxEnv):
    """One task of ``SPECS`` (Gymnasium v5's defaults)."""

    def __post_init__(self) -> None:
        super().__post_init__()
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

    def ctrl_of(self, action):
        return self.ctrl_low + (action + 1.0) * 0.5 * (self.ctrl_high - self.ctrl_low)

    def _post_step(self, data: mjx.Data, model: mjx.Model) -> mjx.Data:
        return mjx.rne_postconstraint(model, data) if self.spec.obs.cfrc_ext else data

    def _cfrc(self, data) -> jax.Array:
        return jnp.clip(data._impl.cfrc_ext[1:], -1.0, 1.0)

    def _obs(self, data) -> jax.Array:
        qvel = data.qvel if self.spec.clip_qvel is None else jnp.clip(
            data.qvel, -self.spec.clip_qvel, self.spec.clip_qvel)
        parts = [data.qpos[self.spec.obs.qpos_skip:], qvel]
        if self.spec.obs.cfrc_ext:
            parts.append(self._cfrc(data).ravel())
        return jnp.concatenate(parts)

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
        return jnp.ones((), bool)

    def _reward(self, data, action, x_before, x_after):
        s = self.spec
        ctrl = self.ctrl_of(action)
        if s.health == "pendulum":  # 1 while the pole stays up
            alive = self._healthy(data).astype(jnp.float32)
            return alive, {"forward_reward": jnp.zeros(()), "ctrl_cost": jnp.zeros(()),
                           "contact_cost": jnp.zeros(())}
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
        if self.spec.normal_qvel:
            qvel = eps * jax.random.normal(k2, (m.nv,))
        else:
            qvel = jax.random.uniform(k2, (m.nv,), minval=-eps, maxval=eps)
        return qpos, qvel
