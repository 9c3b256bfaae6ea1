"""The Walker task set of paper section 5.3 (Table 5.2): planar bodies that run along +x.

Task facts from the original release (``shared/reference/original-walkers/README.md``): frame
skip 4 at a 0.002 s timestep, observation ``[qpos[1:], clip(qvel, -10, 10)]``, reward = forward
speed of the root + 1 (alive) - c * sum(a^2), an alive band per walker.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from mujoco import mjx

from nervenet_jax.envs.base import MjxEnv, finite

# walker -> (control cost c, forward weight, reset noise (uniform qpos, qvel or None for the
# cheetahs' 0.1 * N(0, 1) velocities), alive band)
TASKS = {
    "WalkerHopper": (1e-3, 1.0, (0.005, 0.005), "hopper"),
    "WalkerHalfHumanoid": (1e-3, 1.0, (0.005, 0.005), "upright"),
    "WalkerOstrich": (1e-3, 1.0, (0.005, 0.005), "ostrich"),
    "WalkerKangaroo": (1e-3, 0.5, (0.005, 0.005), "kangaroo"),
    "WalkerWolf": (0.1, 1.0, (0.1, None), "wolf"),
    "WalkerHorse": (0.1, 1.0, (0.1, None), "horse"),
}


@dataclasses.dataclass(frozen=True, eq=False)
class Walker(MjxEnv):
    """One walker of ``TASKS``; the episode ends when the body leaves its alive band."""

    alive_bonus: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.name not in TASKS:
            raise ValueError(f"{self.name}: not a walker of the task set {sorted(TASKS)}")

    @property
    def task(self) -> tuple:
        return TASKS[self.name]

    def _obs(self, data: mjx.Data) -> jax.Array:
        return jnp.concatenate([data.qpos[1:], jnp.clip(data.qvel, -10.0, 10.0)])

    def _x_progress(self, data: mjx.Data) -> jax.Array:
        return data.qpos[0]

    def _reward(self, data, action, x_before, x_after):
        cost, weight = self.task[0], self.task[1]
        forward = weight * (x_after - x_before) / self.dt
        ctrl = cost * jnp.sum(jnp.square(action))
        return forward + self.alive_bonus - ctrl, {
            "forward_reward": forward, "ctrl_cost": ctrl, "contact_cost": jnp.zeros(())}

    def _terminated(self, data: mjx.Data) -> jax.Array:
        height, angle, z = data.qpos[1], data.qpos[2], data.site_xpos[:, 2]
        state = jnp.concatenate([data.qpos, data.qvel])
        sane = jnp.logical_and(finite(state), jnp.all(jnp.abs(state[2:]) < 100.0))
        upright = (height > 0.8) & (height < 2.0) & (angle > -1.0) & (angle < 1.0)
        alive = {
            "hopper": sane & (height > 0.7) & (jnp.abs(angle) < 0.2),
            "upright": upright,
            "ostrich": upright & (z[0] > 1.1) if z.size else upright,
            "kangaroo": upright & (z[0] > 0.8) & (z[0] < 1.6) if z.size else upright,
            "wolf": sane & (z[2] > 1.2) & (z[0] > 0.7) & (z[1] > 0.7) if z.size > 2 else sane,
            "horse": sane & (z[0] > 0.7) & (z[1] > 0.7) if z.size > 1 else sane,
        }[self.task[3]]
        return ~alive

    def sample_initial(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """qpos0 and zero velocities plus the release's noise."""
        k1, k2 = jax.random.split(key)
        nq, nv = self.mj_model.nq, self.mj_model.nv
        pos_noise, vel_noise = self.task[2]
        qpos = jnp.asarray(self.mj_model.qpos0, jnp.float32) + jax.random.uniform(
            k1, (nq,), minval=-pos_noise, maxval=pos_noise)
        if vel_noise is None:
            qvel = 0.1 * jax.random.normal(k2, (nv,))
        else:
            qvel = jax.random.uniform(k2, (nv,), minval=-vel_noise, maxval=vel_noise)
        return qpos, qvel
