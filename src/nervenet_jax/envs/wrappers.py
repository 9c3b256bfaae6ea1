"""Wrappers: automatic reset with episode statistics, and batching by ``vmap`` or ``lax.map``."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from nervenet_jax.envs.base import MjxEnv, State, merge_data, take_data

BATCH_MODES = ("auto", "vmap", "map")
# On CPU, vmap over MJX's level-by-level body-tree scans slows down with the tree's depth and
# collapses for deep trees; lax.map runs the batch one environment at a time instead. Measured
# at 32 envs, vmap against map (docs/benchmarks.md): SnakeFour (depth 4) 16.6k
# against 8.9k env steps/s, SnakeFive (5) 3.6k against 7.5k, CentipedeSix (5) 1.3k each,
# SnakeSix (6) 0.36k against 4.9k, CentipedeEight (6) 0.35k against 0.67k. So vmap up to
# depth 4, lax.map from depth 5.
CPU_VMAP_MAX_DEPTH = 4


@dataclasses.dataclass(frozen=True, eq=False)
class AutoReset:
    """Starts a new episode when one ends, keeping the finished episode's statistics.

    After a done step, ``obs`` is the new episode's first observation, ``info["final_obs"]``
    the last observation of the finished one (for bootstrapping on truncation), and
    ``info["episode"]`` holds the finished episode's return, length and distance.
    """

    env: MjxEnv

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def reset(self, key: jax.Array) -> State:
        key, sub = jax.random.split(key)
        return self.start(self.env.reset(sub), key)

    @staticmethod
    def start(state: State, key: jax.Array) -> State:
        """An auto-reset state beginning at the wrapped env's fresh ``state``."""
        zero = jnp.zeros(())
        info = dict(state.info, rng=key, reset_key=key, final_obs=state.obs, episode_return=zero,
                    episode_length=jnp.zeros((), jnp.int32),
                    episode={"return": zero, "length": jnp.zeros((), jnp.int32),
                             "distance": zero})
        return state.replace(info=info)

    def step(self, state: State, action: jax.Array) -> State:
        stepped = self._step_no_reset(state, action)
        fresh = jax.lax.cond(stepped.done, lambda: self.env.reset(stepped.info["reset_key"]),
                             lambda: _inner(stepped))
        return self._merge(stepped, fresh)

    # The pieces, also used by ``Batched`` to reset a whole batch only when some env is done.
    def _step_no_reset(self, state: State, action: jax.Array) -> State:
        inner = self.env.step(_inner(state), action)
        ep_return = state.info["episode_return"] + inner.reward
        ep_length = state.info["episode_length"] + 1
        done = inner.done
        episode = {
            "return": jnp.where(done, ep_return, state.info["episode"]["return"]),
            "length": jnp.where(done, ep_length, state.info["episode"]["length"]),
            "distance": jnp.where(done, inner.metrics["distance"],
                                  state.info["episode"]["distance"]),
        }
        rng, reset_key = jax.random.split(state.info["rng"])
        info = dict(inner.info, rng=rng, reset_key=reset_key, final_obs=inner.obs,
                    episode_return=ep_return, episode_length=ep_length, episode=episode)
        return inner.replace(info=info)

    @staticmethod
    def _merge(stepped: State, fresh: State) -> State:
        done = stepped.done

        def pick(new: jax.Array, old: jax.Array) -> jax.Array:
            cond = jnp.reshape(done, done.shape + (1,) * (old.ndim - done.ndim))
            return jnp.where(cond, new, old)

        info = dict(stepped.info)
        info["steps"] = pick(fresh.info["steps"], stepped.info["steps"])
        info["x_start"] = pick(fresh.info["x_start"], stepped.info["x_start"])
        if "physics" in stepped.info:  # a new episode's drawn physics (randomisation)
            info["physics"] = jax.tree_util.tree_map(pick, fresh.info["physics"],
                                                     stepped.info["physics"])
        info["episode_return"] = pick(jnp.zeros_like(stepped.info["episode_return"]),
                                      stepped.info["episode_return"])
        info["episode_length"] = pick(jnp.zeros_like(stepped.info["episode_length"]),
                                      stepped.info["episode_length"])
        data = merge_data(done, fresh.data, stepped.data)
        return stepped.replace(data=data, obs=pick(fresh.obs, stepped.obs), info=info)


def _from_pool(pool: State, keys: jax.Array, like: Any = None) -> State:
    """One entry of ``pool`` per key, each picked uniformly at random. Under Warp the
    batch's shared contact buffers come from ``like`` (``mjx.Data`` of a batch of
    ``len(keys)``), if given."""
    index = jax.vmap(lambda k: jax.random.randint(k, (), 0, pool.reward.shape[0]))(keys)
    rest = jax.tree_util.tree_map(lambda x: x[index], pool.replace(data=None))
    return rest.replace(data=take_data(pool.data, index, like))


def _redraw(env: MjxEnv, states: State, keys: jax.Array) -> State:
    """Under randomisation, episodes started from a reset pool with physics drawn from their
    own keys (not the pool entry's): as many draws as restarts, not as pool entries."""
    if env.randomize is None:
        return states
    return states.replace(info=dict(states.info, physics=jax.vmap(env.draw_physics)(keys)))


def _inner(state: State) -> State:
    """The wrapped environment's own view of an auto-reset state."""
    keep = ("steps", "x_start", "physics")
    return state.replace(info={k: state.info[k] for k in keep if k in state.info})


def resolve_batch_mode(env: MjxEnv, mode: str = "auto", backend: str | None = None) -> str:
    """``vmap`` or ``map``: ``auto`` picks ``map`` only for deep bodies on CPU."""
    if mode not in BATCH_MODES:
        raise ValueError(f"unknown batch mode {mode!r}; choose one of {BATCH_MODES}")
    if mode != "auto":
        return mode
    from nervenet_jax.envs.base import tree_depth

    backend = backend or jax.default_backend()
    deep = tree_depth(env.mj_model) > CPU_VMAP_MAX_DEPTH
    return "map" if backend == "cpu" and deep else "vmap"


def _batch(fn: Callable, mode: str) -> Callable:
    if mode == "vmap":
        return jax.vmap(fn)
    return lambda *args: jax.lax.map(lambda xs: fn(*xs), args)


@dataclasses.dataclass(frozen=True, eq=False)
class Batched:
    """A batch of environments: ``reset(keys)`` and ``step(states, actions)`` over axis 0.

    Wrapping an ``AutoReset`` env, the batch is reset only on steps where some env is done,
    so a vmapped batch does not pay for a reset on every step. With a reset pool
    (``reset_pool(keys)``, passed to ``start_from`` and ``step``) a finished episode restarts
    from a pool entry picked at random instead of from a freshly sampled state, so the
    program that holds ``step`` does not contain the reset's rejection sampling and
    ``mjx.forward`` (about as much to compile as the physics step itself).
    """

    env: MjxEnv | AutoReset
    mode: str = "auto"
    # how many such batches one outer vmap steps together (vmapped seeds): MuJoCo Warp's
    # contact buffer, shared by everything a step batches, is sized for runs x batch
    runs: int = 1

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise ValueError(f"runs must be >= 1, got {self.runs}")
        base = self._base()
        if base.physics_impl == "warp" and self.mode == "map":
            raise ValueError(f"{base.name}: MuJoCo Warp steps a batch in one call (vmap); "
                             "batch_mode 'map' needs physics_impl 'jax'")
        mode = "vmap" if base.physics_impl == "warp" else resolve_batch_mode(base, self.mode)
        object.__setattr__(self, "mode", mode)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def _base(self) -> MjxEnv:
        return self.env.env if isinstance(self.env, AutoReset) else self.env

    def _for(self, n: int) -> MjxEnv | AutoReset:
        """The wrapped env laid out for a batch of ``n``: under Warp, whose contact buffer
        is shared by the batch, sized for ``n`` x ``runs`` environments; otherwise the env
        itself."""
        base = self._base()
        if base.physics_impl != "warp" or base.warp_worlds == n * self.runs:
            return self.env
        sized = dataclasses.replace(base, warp_worlds=n * self.runs)
        return AutoReset(sized) if isinstance(self.env, AutoReset) else sized

    def _blank(self, n: int) -> Any:
        """Under Warp, an ``mjx.Data`` whose shared buffers fit a batch of ``n`` (else
        None)."""
        if self._base().physics_impl != "warp":
            return None
        sized = self._for(n)
        sized = sized.env if isinstance(sized, AutoReset) else sized
        return sized.blank_data(sized.mjx_model)

    def reset(self, keys: jax.Array) -> State:
        return _batch(self._for(keys.shape[0]).reset, self.mode)(keys)

    def reset_pool(self, keys: jax.Array) -> State:
        """``len(keys)`` fresh initial states of the wrapped env (a pool to restart from)."""
        self._auto()
        return _batch(self._for(keys.shape[0]).env.reset, self.mode)(keys)

    def start_from(self, pool: State, keys: jax.Array) -> State:
        """Auto-reset states, one per key, each starting at a random entry of ``pool``."""
        base = self._auto().env
        picked = _from_pool(pool, keys, self._blank(keys.shape[0]))
        return jax.vmap(AutoReset.start)(_redraw(base, picked, keys), keys)

    def begin(self, key: jax.Array, num_envs: int, pool_size: int = 0
              ) -> tuple[State, State | None]:
        """``num_envs`` starting states and the reset pool they restart from.

        ``pool_size`` 0: fresh resets and no pool (``None``); otherwise a pool of that many
        initial states, sampled once from ``key``, that the batch starts and restarts from.
        """
        if pool_size <= 0:
            return self.reset(jax.random.split(key, num_envs)), None
        k_pool, key = jax.random.split(key)
        pool = self.reset_pool(jax.random.split(k_pool, pool_size))
        return self.start_from(pool, jax.random.split(key, num_envs)), pool

    def _auto(self) -> AutoReset:
        if not isinstance(self.env, AutoReset):
            raise ValueError("a reset pool needs a Batched(AutoReset(env))")
        return self.env

    def step(self, states: State, actions: jax.Array, pool: State | None = None) -> State:
        if not isinstance(self.env, AutoReset):
            if pool is not None:
                raise ValueError("a reset pool needs a Batched(AutoReset(env))")
            return _batch(self.env.step, self.mode)(states, actions)
        auto = self._for(actions.shape[0])
        stepped = _batch(auto._step_no_reset, self.mode)(states, actions)

        def reset_all() -> State:
            keys = stepped.info["reset_key"]
            if pool is None:
                return _batch(auto.env.reset, self.mode)(keys)
            return _redraw(auto.env, _from_pool(pool, keys, stepped.data), keys)

        fresh = jax.lax.cond(jnp.any(stepped.done), reset_all, lambda: _inner(stepped))
        return AutoReset._merge(stepped, fresh)
