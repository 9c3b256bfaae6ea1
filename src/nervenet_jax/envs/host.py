"""The same environments on C MuJoCo (``mujoco.mj_step``), for fast faithful evaluation on CPU.

MJX's RK4 with MuJoCo's default 100 / 50 solver iterations (the ``faithful`` profile) is slow
to compile and to run on a CPU; C MuJoCo runs exactly the original release's physics at a few
thousand steps per second per core. ``HostEnv`` steps a batch of ``mujoco.MjData`` in threads
(MuJoCo releases the GIL inside ``mj_step``) and computes observations, rewards and termination
with the env's own task hooks, jitted and vmapped over a ``HostData`` that carries the fields
of ``mjx.Data`` the hooks read. So there is one definition of each task, whichever physics runs.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from nervenet_jax.envs.base import MjxEnv
from nervenet_jax.envs.centipede import MAX_RESET_TRIES


@struct.dataclass
class HostImpl:
    cfrc_ext: jax.Array


@struct.dataclass
class HostData:
    """The fields of ``mjx.Data`` the task hooks read, copied out of ``mujoco.MjData``."""

    qpos: jax.Array
    qvel: jax.Array
    xpos: jax.Array
    xquat: jax.Array
    site_xpos: jax.Array
    qfrc_constraint: jax.Array
    _impl: HostImpl


class StepResult(struct.PyTreeNode):
    obs: jax.Array
    reward: jax.Array
    terminated: jax.Array
    x_position: jax.Array
    nonfinite: jax.Array


def _task_fns(env: MjxEnv) -> tuple[Any, Any]:
    """Jitted, batched (observation, progress) and step outcome from the env's task hooks."""

    def start(data: HostData) -> tuple[jax.Array, jax.Array, jax.Array]:
        return env._obs(data), env._x_progress(data), env._terminated(data)

    def outcome(data: HostData, action: jax.Array, x_before: jax.Array,
                ok: jax.Array) -> StepResult:
        x_after = env._x_progress(data)
        reward, _ = env._reward(data, action, x_before, x_after)
        terminated = jnp.logical_or(~ok, env._terminated(data))
        return StepResult(jnp.nan_to_num(env._obs(data)), jnp.where(ok, reward, 0.0),
                          terminated, x_after, (~ok).astype(jnp.float32))

    return jax.jit(jax.vmap(start)), jax.jit(jax.vmap(outcome))


class HostEnv:
    """``n`` copies of ``env`` on C MuJoCo with the env's physics profile, frame skip and task.

    Not pure (``mujoco.MjData`` is mutable): ``reset(keys)`` starts every copy, ``step(action,
    active)`` advances the active ones.
    """

    def __init__(self, env: MjxEnv, n: int, threads: int | None = None) -> None:
        if n <= 0:
            raise ValueError(f"the number of environments must be positive, got {n}")
        self.env, self.n = env, n
        self.model = env.mj_model
        self.datas = [mujoco.MjData(self.model) for _ in range(n)]
        self.threads = max(1, min(threads or os.cpu_count() or 1, n))
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self._start, self._outcome = _task_fns(env)
        self._sample = jax.jit(jax.vmap(env.sample_initial))
        self._chunks = np.array_split(np.arange(n), self.threads)
        self._bad = mujoco.mjtWarning.mjWARN_BADQACC
        self.x = np.zeros(n, np.float32)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()

    # -- physics on the host ------------------------------------------------------------------
    def _map(self, fn, idx: np.ndarray) -> None:
        chunks = [c[np.isin(c, idx)] for c in self._chunks]
        if self._pool is None:
            for c in chunks:
                fn(c)
        else:
            list(self._pool.map(fn, chunks))

    def _gather(self) -> HostData:
        ds = self.datas
        return HostData(np.stack([d.qpos for d in ds]).astype(np.float32),
                        np.stack([d.qvel for d in ds]).astype(np.float32),
                        np.stack([d.xpos for d in ds]).astype(np.float32),
                        np.stack([d.xquat for d in ds]).astype(np.float32),
                        np.stack([d.site_xpos for d in ds]).astype(np.float32).reshape(
                            self.n, self.model.nsite, 3),
                        np.stack([d.qfrc_constraint for d in ds]).astype(np.float32),
                        HostImpl(np.stack([d.cfrc_ext for d in ds]).astype(np.float32)))

    def _place(self, idx: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        def place(chunk):
            for i in chunk:
                d = self.datas[i]
                mujoco.mj_resetData(self.model, d)
                d.qpos[:], d.qvel[:] = qpos[i], qvel[i]
                mujoco.mj_forward(self.model, d)
                mujoco.mj_rnePostConstraint(self.model, d)

        self._map(place, idx)

    # -- interface ----------------------------------------------------------------------------
    def reset(self, keys: jax.Array, max_tries: int = MAX_RESET_TRIES) -> np.ndarray:
        """Start every copy from ``keys`` (one per copy); starts that are already terminal are
        drawn again, as the MJX env does. Returns the observations."""
        chain, draw = jnp.asarray(keys), jnp.asarray(keys)
        todo = np.arange(self.n)
        for _ in range(max_tries + 1):
            qpos, qvel = (np.asarray(x, np.float64) for x in self._sample(draw))
            self._place(todo, qpos, qvel)
            obs, x, term = (np.asarray(v) for v in self._start(self._gather()))
            todo = np.flatnonzero(term)
            if not todo.size:
                break
            split = jax.vmap(jax.random.split)(chain)
            chain, draw = split[:, 0], split[:, 1]
        self.x = x
        return obs

    def step(self, action: np.ndarray, active: np.ndarray | None = None) -> StepResult:
        """Advance the ``active`` copies (all by default) ``frame_skip`` physics steps."""
        action = np.clip(np.nan_to_num(np.asarray(action, np.float64)), -1.0, 1.0)
        active = np.ones(self.n, bool) if active is None else np.asarray(active, bool)
        ok = np.ones(self.n, bool)
        skip = self.env.frame_skip
        ctrl = self.env.ctrl_of(action)

        def advance(chunk):
            for i in chunk:
                d = self.datas[i]
                before = d.warning[self._bad].number
                d.ctrl[:] = ctrl[i]
                mujoco.mj_step(self.model, d, nstep=skip)
                mujoco.mj_rnePostConstraint(self.model, d)
                ok[i] = (d.warning[self._bad].number == before
                         and np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())

        self._map(advance, np.flatnonzero(active))
        result = self._outcome(self._gather(), jnp.asarray(action, jnp.float32),
                               jnp.asarray(self.x), jnp.asarray(ok))
        result = jax.tree_util.tree_map(np.asarray, result)
        self.x = np.where(active, result.x_position, self.x)
        return result
