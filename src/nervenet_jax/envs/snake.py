"""Snake-N: Gym's Swimmer with N pods, swimming along +x in a viscous fluid."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from nervenet_jax.envs.base import MjxEnv

RESET_NOISE = 0.1


@dataclasses.dataclass(frozen=True, eq=False)
class Snake(MjxEnv):
    """Reward: forward speed of the head's ``tip`` site minus a small control cost; no
    termination except a non-finite physics state."""

    num_pods: int = 3
    ctrl_cost_coeff: float = 3e-4

    def __post_init__(self) -> None:
        super().__post_init__()
        tip = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_SITE, "tip")
        if tip < 0:
            raise ValueError(f"{self.name}: a snake model needs a site named 'tip'")
        object.__setattr__(self, "tip_id", tip)

    def _obs(self, data: mjx.Data) -> jax.Array:
        return jnp.concatenate([data.qpos[2:], data.qvel])

    def _x_progress(self, data: mjx.Data) -> jax.Array:
        return data.site_xpos[self.tip_id, 0]

    def _reward(self, data, action, x_before, x_after):
        forward = (x_after - x_before) / self.dt
        ctrl = self.ctrl_cost_coeff / self.num_pods * jnp.sum(jnp.square(action))
        return forward - ctrl, {"forward_reward": forward, "ctrl_cost": ctrl,
                                "contact_cost": jnp.zeros(())}

    def sample_initial(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """qpos0 plus uniform noise, uniform velocities (scale ``RESET_NOISE``)."""
        k1, k2 = jax.random.split(key)
        nq, nv = self.mj_model.nq, self.mj_model.nv
        qpos = jnp.asarray(self.mj_model.qpos0, jnp.float32) + jax.random.uniform(
            k1, (nq,), minval=-RESET_NOISE, maxval=RESET_NOISE)
        qvel = jax.random.uniform(k2, (nv,), minval=-RESET_NOISE, maxval=RESET_NOISE)
        return qpos, qvel
