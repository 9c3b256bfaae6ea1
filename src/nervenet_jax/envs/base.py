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
from nervenet_jax.envs.randomize import Randomize, draw, scaled_model
from nervenet_jax.graph import AgentGraph, ObsSpec, from_mjcf

# MJX's implementations: "jax" (XLA) and "warp" (MuJoCo Warp kernels called from the XLA
# program; needs warp-lang, the mujoco-mjx[warp] extra)
PHYSICS_IMPLS = ("jax", "warp")
PHYSICS_STREAM = 0x5CA1E  # folded into a reset key to draw the episode's physics scales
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


def warp_installed() -> bool:
    """Whether MJX can run MuJoCo Warp here (an MJX with Warp support, warp-lang importable)."""
    try:
        from mujoco.mjx import warp as mjx_warp
    except ImportError:
        return False
    return bool(getattr(mjx_warp, "WARP_INSTALLED", False))


def pick_physics_impl(impl: str) -> str:
    """``impl``, or for ``"auto"`` the implementation that steps fastest here: MuJoCo Warp
    where it is installed and JAX runs on a GPU (CentipedeSix at 4096 envs on one H200: 6.7x
    the JAX step's raw speed under ``fast``, 45x under ``faithful``, docs/benchmarks.md);
    MJX's JAX implementation elsewhere (on a CPU Warp's kernels are about 200x slower)."""
    if impl != "auto":
        return impl
    return "warp" if jax.default_backend() == "gpu" and warp_installed() else "jax"


def check_physics_impl(impl: str) -> None:
    """``ValueError`` in one line for an unknown implementation or a missing Warp."""
    if impl not in PHYSICS_IMPLS:
        raise ValueError(f"unknown physics implementation {impl!r}; choose one of "
                         f"{list(PHYSICS_IMPLS)}")
    if impl == "warp" and not warp_installed():
        raise ValueError("physics_impl 'warp' needs MuJoCo Warp: pip install "
                         "'nervenet-jax[warp]' (warp-lang)")


def put_physics(model: mujoco.MjModel, impl: str, contact_forces: bool,
                device: jax.Device) -> mjx.Model:
    """The MJX model of ``model`` on ``device`` under ``impl``. ``contact_forces``: every step
    also computes the bodies' contact forces (``cfrc_ext``), which Warp does inside its step
    (its option ``run_rne_postconstraint``) and MJX's JAX step leaves to
    ``mjx.rne_postconstraint`` (``MjxEnv._post_step``)."""
    mx = mjx.put_model(model, impl=impl, device=device)
    if impl != "warp":
        return mx
    import mujoco.mjx.third_party.mujoco_warp as mjw

    # the profiles cap the solver's iterations on purpose: Warp's printed warning for reaching
    # the cap is dropped (its contact and constraint overflow warnings stay)
    overflow = mjw.OverflowType
    quiet = int(mx.opt._impl.warn_overflow) & ~int(overflow.ITERATIONS | overflow.LS_ITERATIONS)
    return mx.replace(opt=mx.opt.replace(_impl=mx.opt._impl.replace(
        warn_overflow=quiet,
        run_rne_postconstraint=bool(mx.opt._impl.run_rne_postconstraint) or contact_forces)))


def merge_data(done: jax.Array, new: mjx.Data, old: mjx.Data) -> mjx.Data:
    """``new`` where ``done`` (per environment, leading axes), else ``old``. Under Warp the
    batch's shared contact buffers (scratch that every step rewrites) stay ``old``'s."""
    if old.impl == mjx.Impl.WARP:
        merge = lambda d, n, o: o.where(d, n)  # noqa: E731
        for _ in range(done.ndim):
            merge = jax.vmap(merge)
        return merge(done, new, old)

    def pick(n: jax.Array, o: jax.Array) -> jax.Array:
        return jnp.where(jnp.reshape(done, done.shape + (1,) * (o.ndim - done.ndim)), n, o)

    return jax.tree_util.tree_map(pick, new, old)


def take_data(data: mjx.Data, index: jax.Array, like: mjx.Data | None = None) -> mjx.Data:
    """Entries ``index`` of a batch of ``mjx.Data``. Under Warp the shared contact buffers
    are not indexed: ``like``'s (a batch of the new size) are taken, or ``data``'s."""
    if data.impl != mjx.Impl.WARP:
        return jax.tree_util.tree_map(lambda x: x[index], data)
    taken = data[index]
    if like is None:
        return taken
    from mujoco.mjx.warp import types as warp_types

    # the shared buffers' sizes are static fields: build on ``like``'s tree, not ``taken``'s
    own = {jax.tree_util.keystr(p): x for p, x in jax.tree_util.tree_flatten_with_path(taken)[0]}
    paths, treedef = jax.tree_util.tree_flatten_with_path(like)
    return treedef.unflatten([
        x if mjx.tree_path_to_attr_str(p) in warp_types.DATA_NON_VMAP
        else own[jax.tree_util.keystr(p)] for p, x in paths])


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
    # Domain randomisation (``envs/randomize.py``): physics scales drawn at every reset
    randomize: Randomize | None = None
    # MJX's implementation (PHYSICS_IMPLS); Warp steps RK4 by its own integrator
    physics_impl: str = "jax"
    # Warp only: how many environments one batch steps at once. Warp keeps one contact buffer
    # for the whole batch, sized here (``Batched`` sets it); JAX's step ignores it.
    warp_worlds: int = 1

    def __post_init__(self) -> None:
        if self.rk4_loop not in RK4_LOOPS:
            raise ValueError(f"unknown rk4_loop {self.rk4_loop!r}; choose one of {RK4_LOOPS}")
        check_physics_impl(self.physics_impl)
        warp = self.physics_impl == "warp"
        if self.warp_worlds < 1:
            raise ValueError(f"warp_worlds must be >= 1, got {self.warp_worlds}")
        rk4 = self.mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
        rolled = self.rk4_loop == "rolled" and rk4 and not warp  # the loop matters under RK4
        if rolled and (problem := rolled_rk4_problem(self.mj_model)):
            raise ValueError(f"{self.name}: {problem}; pass rk4_loop='mjx' (mjx.step)")
        # this process's own device: of several processes (hosts), jax.devices()[0] (MJX's
        # default) is process 0's, which the others cannot hold constants on
        object.__setattr__(self, "mjx_model", put_physics(
            self.mj_model, self.physics_impl, self.reads_contact_forces,
            jax.local_devices()[0]))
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
    def reads_contact_forces(self) -> bool:
        """Whether the task reads the bodies' contact forces (``cfrc_ext``: a contact cost or
        an observation)."""
        return False

    @property
    def action_size(self) -> int:
        return int(self.mj_model.nu)

    @property
    def dt(self) -> float:
        return float(self.mj_model.opt.timestep) * self.frame_skip

    def ctrl_of(self, action):
        """The controls of actions in [-1, 1] (numpy or jax arrays): the actions themselves
        for the built-in bodies, whose control ranges are [-1, 1]."""
        return action

    def model_for(self, info: dict[str, Any]) -> mjx.Model:
        """The MJX model of an episode: the env's own, scaled by the episode's drawn physics
        (``info["physics"]``) under randomisation."""
        return scaled_model(self.mjx_model, info["physics"]) if "physics" in info \
            else self.mjx_model

    def draw_physics(self, key: jax.Array) -> dict[str, jax.Array]:
        """An episode's physics scales (``randomize``), from its reset key."""
        return draw(self.randomize, jax.random.fold_in(key, PHYSICS_STREAM))

    def reset(self, key: jax.Array) -> State:
        """A fresh episode from ``key`` (pure)."""
        info: dict[str, Any] = {}
        if self.randomize is not None:
            info["physics"] = self.draw_physics(key)
        data, x0 = self._reset_data(key, self.model_for(info))
        zero = jnp.zeros(())
        metrics = {k: zero for k in METRIC_KEYS}
        metrics["x_position"] = x0
        info.update(steps=jnp.zeros((), jnp.int32), x_start=x0)
        return State(data=data, obs=self._obs(data), reward=zero, done=jnp.zeros((), bool),
                     terminated=jnp.zeros((), bool), truncated=jnp.zeros((), bool),
                     metrics=metrics, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        """Advance ``frame_skip`` physics steps under ``action`` (clipped to [-1, 1])."""
        action = jnp.clip(jnp.nan_to_num(action), -1.0, 1.0)
        x_before = self._x_progress(state.data)
        data = state.data.replace(ctrl=self.ctrl_of(action))
        model = self.model_for(state.info)

        def physics_step(d: mjx.Data, _: Any) -> tuple[mjx.Data, None]:
            return self.physics_step(model, d), None

        data, _ = jax.lax.scan(physics_step, data, None, length=self.frame_skip)
        data = self._post_step(data, model)
        ok = finite(data.qpos, data.qvel, data.qacc)
        # A non-finite state is replaced by the previous one (so NaN never spreads) and ends
        # the episode; auto-reset then starts a new one.
        data = merge_data(~ok, state.data, data)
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
    def _post_step(self, data: mjx.Data, model: mjx.Model) -> mjx.Data:
        """The contact forces of a task that reads them (Warp's step computes them itself)."""
        if self.reads_contact_forces and self.physics_impl == "jax":
            return mjx.rne_postconstraint(model, data)
        return data

    def blank_data(self, model: mjx.Model) -> mjx.Data:
        """A fresh ``mjx.Data`` for ``model`` (Warp's is laid out from the C model)."""
        if self.physics_impl == "warp":
            per_world = mjx.make_data(self.mj_model, impl="warp")._impl.naconmax
            return mjx.make_data(self.mj_model, impl="warp",
                                 naconmax=int(per_world) * self.warp_worlds)
        return mjx.make_data(model, impl="jax")

    def sample_initial(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """An episode's initial (qpos, qvel) before any rejection (pure ``jax.random``)."""
        raise NotImplementedError

    def _reset_data(self, key: jax.Array, model: mjx.Model) -> tuple[mjx.Data, jax.Array]:
        """The episode's first ``mjx.Data`` (from ``sample_initial``) and its x progress."""
        qpos, qvel = self.sample_initial(key)
        data = self._data_from(qpos, qvel, model)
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

    def _data_from(self, qpos: jax.Array, qvel: jax.Array, model: mjx.Model) -> mjx.Data:
        """``mjx.Data`` at (qpos, qvel), with positions and contact forces computed."""
        data = self.blank_data(model).replace(qpos=qpos, qvel=qvel)
        return self._post_step(mjx.forward(model, data), model)
