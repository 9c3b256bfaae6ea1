"""Centipede-N and CpCentipede-N (NerveNet's size- and disability-transfer agents)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from nervenet_jax.envs.base import MjxEnv, finite

RESET_NOISE = 0.1
MAX_RESET_TRIES = 100


@dataclasses.dataclass(frozen=True, eq=False)
class Centipede(MjxEnv):
    """Run along +x. Reward: forward speed of the last torso, minus control and contact costs,
    plus a survive bonus; the episode ends when a torso leaves its height band or the body
    twists apart (see ``shared/reference/original-nervenet.md`` section 1)."""

    num_legs: int = 4
    survive_bonus: float = 1.0
    height_range: tuple[float, float] = (0.35, 1.15)
    max_torso_dy: float = 0.45

    def __post_init__(self) -> None:
        super().__post_init__()
        torsos = [mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, f"torso_{i}")
                  for i in range(self.num_legs // 2)]
        if min(torsos) < 0:
            raise ValueError(f"{self.name}: a centipede model needs bodies torso_0.."
                             f"torso_{self.num_legs // 2 - 1}")
        object.__setattr__(self, "torso_ids", jnp.array(torsos, jnp.int32))

    @property
    def ctrl_cost_weight(self) -> float:
        return 2.0 / self.num_legs

    @property
    def contact_cost_weight(self) -> float:
        return 2e-3 / self.num_legs

    @property
    def reads_contact_forces(self) -> bool:
        return True  # the contact cost

    def _cfrc(self, data: mjx.Data) -> jax.Array:
        return jnp.clip(data._impl.cfrc_ext, -1.0, 1.0)

    def _obs(self, data: mjx.Data) -> jax.Array:
        return jnp.concatenate([data.qpos[2:], data.qvel, self._cfrc(data).ravel()])

    def _x_progress(self, data: mjx.Data) -> jax.Array:
        return data.xpos[self.torso_ids[-1], 0]

    def _reward(self, data, action, x_before, x_after):
        forward = (x_after - x_before) / self.dt
        ctrl = self.ctrl_cost_weight * jnp.sum(jnp.square(action))
        contact = self.contact_cost_weight * jnp.sum(jnp.square(self._cfrc(data)))
        reward = forward - ctrl - contact + self.survive_bonus
        return reward, {"forward_reward": forward, "ctrl_cost": ctrl, "contact_cost": contact}

    def _terminated(self, data: mjx.Data) -> jax.Array:
        z = data.xpos[self.torso_ids, 2]
        y = data.xpos[self.torso_ids, 1]
        lo, hi = self.height_range
        upright = jnp.all((z > lo) & (z < hi))
        aligned = jnp.all(jnp.abs(jnp.diff(y)) < self.max_torso_dy)
        return ~(finite(data.qpos, data.qvel) & upright & aligned)

    def sample_initial(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """qpos0 plus uniform noise, Gaussian joint velocities (scale ``RESET_NOISE``)."""
        k1, k2 = jax.random.split(key)
        nq, nv = self.mj_model.nq, self.mj_model.nv
        qpos = jnp.asarray(self.mj_model.qpos0, jnp.float32) + jax.random.uniform(
            k1, (nq,), minval=-RESET_NOISE, maxval=RESET_NOISE)
        return qpos, RESET_NOISE * jax.random.normal(k2, (nv,))

    def _reset_data(self, key: jax.Array, model: mjx.Model) -> tuple[mjx.Data, jax.Array]:
        sample = self.sample_initial

        def bad(qpos: jax.Array) -> jax.Array:
            d = self.blank_data(self.mjx_model).replace(qpos=qpos)
            return self._terminated(mjx.kinematics(self.mjx_model, d))

        def cond(carry):
            _, qpos, _, tries = carry
            return bad(qpos) & (tries < MAX_RESET_TRIES)

        def body(carry):
            k, _, _, tries = carry
            k, sub = jax.random.split(k)
            qpos, qvel = sample(sub)
            return k, qpos, qvel, tries + 1

        # First draw from ``key``, redraws from ``split(key)[1]``, ``split(split(key)[0])[1]``...
        # (``envs.host.HostEnv.reset`` draws the same sequence).
        qpos, qvel = sample(key)
        _, qpos, qvel, _ = jax.lax.while_loop(cond, body, (key, qpos, qvel, 0))
        data = self._data_from(qpos, qvel, model)
        return data, self._x_progress(data)
