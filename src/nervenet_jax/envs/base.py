"""Functional MJX environments: ``State``, physics profiles and the shared ``MjxEnv`` base.

An environment is an immutable Python object holding the static model; ``reset(key)`` and
``step(state, action)`` are pure functions of explicit ``State`` pytrees (jit- and vmap-able).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from nervenet_jax.envs.integrate import (
    DEFAULT_RK4_LOOP,
    RK4_LOOPS,
    rk4_step,
    rolled_rk4_problem,
)
from nervenet_jax.graph import AgentGraph, ObsSpec, from_mjcf

METRIC_KEYS = ("forward_reward", "ctrl_cost", "contact_cost", "x_position", "distance",
               "nonfinite")


@struct.dataclass
class State:
    """One environment's state (or a batch of them, with leading axes).

    ``done`` is ``terminated | truncated``: training bootstraps on ``truncated`` (the time
    limit) but not on ``terminated`` (a fall, or a non-finite physics state).
    """

    data: mjx.Data
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    metrics: dict[str, jax.Array]
    info: dict[str, Any]


class PhysicsProfile(NamedTuple):
    """Solver and integrator settings applied on top of the model's own options.

    ``None`` keeps what the MJCF says (the original's settings, or MuJoCo's defaults).
    """

    integrator: str | None = None  # "euler", "rk4", "implicitfast"
    iterations: int | None = None
    ls_iterations: int | None = None


PROFILES: dict[str, PhysicsProfile] = {
    # The original release: RK4 from the MJCF and MuJoCo's default 100 / 50 solver iterations.
    "faithful": PhysicsProfile(),
    # Chosen by measurement on one H100 (docs/benchmarks.md): Euler, few solver iterations.
    "fast": PhysicsProfile(integrator="euler", iterations=4, ls_iterations=8),
}

_INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4,
                "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}


def apply_profile(model: mujoco.MjModel, profile: str | PhysicsProfile,
                  **overrides: Any) -> mujoco.MjModel:
    """A copy of ``model`` with the profile's (and ``overrides``') solver settings."""
    if isinstance(profile, str):
        if profile not in PROFILES:
            raise ValueError(f"unknown physics profile {profile!r}; known: {sorted(PROFILES)}")
        profile = PROFILES[profile]
    profile = profile._replace(**{k: v for k, v in overrides.items() if v is not None})
    model = copy.copy(model)
    if profile.integrator is not None:
        if profile.integrator not in _INTEGRATORS:
            raise ValueError(f"unknown integrator {profile.integrator!r}; "
                             f"known: {sorted(_INTEGRATORS)}")
        model.opt.integrator = _INTEGRATORS[profile.integrator]
    if profile.iterations is not None:
        model.opt.iterations = int(profile.iterations)
    if profile.ls_iterations is not None:
        model.opt.ls_iterations = int(profile.ls_iterations)
    return model


def tree_depth(model: mujoco.MjModel) -> int:
    """Depth of the deepest body below the world (1 for a body attached to the world)."""
    depth = np.zeros(model.nbody, int)
    for b in range(1, model.nbody):
        depth[b] = depth[model.body_parentid[b]] + 1
    return int(depth.max())


def finite(*arrays: jax.Array) -> jax.Array:
    """True where every array is entirely finite (reduced over all axes)."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in arrays]))


@dataclasses.dataclass(frozen=True, eq=False)
class MjxEnv:
    """Shared machinery of the NerveNet MJX environments; subclasses define the task."""

    name: str
    mj_model: mujoco.MjModel
    frame_skip: int
    max_steps: int
    obs_spec: ObsSpec
    profile: str = "faithful"
    # RK4 only: "rolled" evaluates the four stages in one loop, compiling MJX's forward
    # dynamics once (envs/integrate.py); "mjx" calls mjx.step, which compiles them four times
    rk4_loop: str = DEFAULT_RK4_LOOP

    def __post_init__(self) -> None:
        if self.rk4_loop not in RK4_LOOPS:
            raise ValueError(f"unknown rk4_loop {self.rk4_loop!r}; choose one of {RK4_LOOPS}")
        rk4 = self.mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
        rolled = self.rk4_loop == "rolled" and rk4  # the loop matters under RK4 only
        if rolled and (problem := rolled_rk4_problem(self.mj_model)):
            raise ValueError(f"{self.name}: {problem}; pass rk4_loop='mjx' (mjx.step)")
        object.__setattr__(self, "mjx_model", mjx.put_model(self.mj_model, impl="jax"))
        object.__setattr__(self, "graph", from_mjcf(self.mj_model, self.obs_spec, name=self.name))
        object.__setattr__(self, "physics_step", rk4_step if rolled else mjx.step)

    # -- interface --------------------------------------------------------------------------
    mjx_model: mjx.Model = dataclasses.field(init=False, repr=False)
    graph: AgentGraph = dataclasses.field(init=False, repr=False)
    # (mjx.Model, mjx.Data) -> mjx.Data: one physics step (rk4_step or mjx.step)
    physics_step: Any = dataclasses.field(init=False, repr=False)

    @property
    def observation_size(self) -> int:
        return self.obs_spec.size(self.mj_model)

    @property
    def action_size(self) -> int:
        return int(self.mj_model.nu)

    @property
    def dt(self) -> float:
        return float(self.mj_model.opt.timestep) * self.frame_skip

    def reset(self, key: jax.Array) -> State:
        """A fresh episode from ``key`` (pure)."""
        data, x0 = self._reset_data(key)
        zero = jnp.zeros(())
        metrics = {k: zero for k in METRIC_KEYS}
        metrics["x_position"] = x0
        info = {"steps": jnp.zeros((), jnp.int32), "x_start": x0}
        return State(data=data, obs=self._obs(data), reward=zero, done=jnp.zeros((), bool),
                     terminated=jnp.zeros((), bool), truncated=jnp.zeros((), bool),
                     metrics=metrics, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        """Advance ``frame_skip`` physics steps under ``action`` (clipped to [-1, 1])."""
        action = jnp.clip(jnp.nan_to_num(action), -1.0, 1.0)
        x_before = self._x_progress(state.data)
        data = state.data.replace(ctrl=action)

        def physics_step(d: mjx.Data, _: Any) -> tuple[mjx.Data, None]:
            return self.physics_step(self.mjx_model, d), None

        data, _ = jax.lax.scan(physics_step, data, None, length=self.frame_skip)
        data = self._post_step(data)
        ok = finite(data.qpos, data.qvel, data.qacc)
        # A non-finite state is replaced by the previous one (so NaN never spreads) and ends
        # the episode; auto-reset then starts a new one.
        data = jax.tree_util.tree_map(lambda new, old: jnp.where(ok, new, old), data, state.data)
        x_after = self._x_progress(data)
        reward, parts = self._reward(data, action, x_before, x_after)
        terminated = jnp.logical_or(~ok, self._terminated(data))
        steps = state.info["steps"] + 1
        truncated = jnp.logical_and(steps >= self.max_steps, ~terminated)
        obs = jnp.nan_to_num(self._obs(data))
        metrics = dict(parts, x_position=x_after, distance=x_after - state.info["x_start"],
                       nonfinite=(~ok).astype(jnp.float32))
        return state.replace(
            data=data, obs=obs, reward=jnp.where(ok, jnp.nan_to_num(reward), 0.0),
            done=jnp.logical_or(terminated, truncated), terminated=terminated,
            truncated=truncated, metrics=metrics, info=dict(state.info, steps=steps))

    # -- task hooks -----------------------------------------------------------------------
    def _post_step(self, data: mjx.Data) -> mjx.Data:
        return data

    def sample_initial(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """An episode's initial (qpos, qvel) before any rejection (pure ``jax.random``)."""
        raise NotImplementedError

    def _reset_data(self, key: jax.Array) -> tuple[mjx.Data, jax.Array]:
        """The episode's first ``mjx.Data`` (from ``sample_initial``) and its x progress."""
        qpos, qvel = self.sample_initial(key)
        data = self._data_from(qpos, qvel)
        return data, self._x_progress(data)

    def _obs(self, data: mjx.Data) -> jax.Array:
        raise NotImplementedError

    def _x_progress(self, data: mjx.Data) -> jax.Array:
        raise NotImplementedError

    def _reward(self, data: mjx.Data, action: jax.Array, x_before: jax.Array,
                x_after: jax.Array) -> tuple[jax.Array, dict[str, jax.Array]]:
        raise NotImplementedError

    def _terminated(self, data: mjx.Data) -> jax.Array:
        return jnp.zeros((), bool)

    def _data_from(self, qpos: jax.Array, qvel: jax.Array) -> mjx.Data:
        """``mjx.Data`` at (qpos, qvel), with positions and contact forces computed."""
        data = mjx.make_data(self.mjx_model, impl="jax").replace(qpos=qpos, qvel=qvel)
        return self._post_step(mjx.forward(self.mjx_model, data))
