"""The bodies of a training program as one batch: ``BodySet``.

One body is one batched MJX env (``envs.Batched``) and its observations as they are. Several
bodies are one batched env each (MJX cannot batch different models), stepped one after
another inside the same program; their observations are padded to a common size and stacked
on a leading axis of bodies, so the policy runs on all of them in one pass, and each has its
own observation normaliser. Arrays of a rollout are ``(T, n, ...)`` for one body and
``(T, B, n, ...)`` for several; a PPO batch is ``(T * n, ...)`` or ``(B, T * n, ...)``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from nervenet_jax import envs
from nervenet_jax import graph as graph_lib
from nervenet_jax.models import Network
from nervenet_jax.ppo import RunningStats, init_stats, normalize, pool_stats, update_stats
from nervenet_jax.sharding import Layout

if TYPE_CHECKING:
    from nervenet_jax.factory import Setup


@dataclasses.dataclass(frozen=True, eq=False)
class BodySet:
    """The batched envs of one or several bodies (``from_setup``).

    ``groups``: per body, the normaliser's pooling groups (``graph.observation_groups``) or
    None for statistics per entry. ``layout``: the devices the env batch is split over (each
    device steps its own envs).
    """

    batcheds: tuple[envs.Batched, ...]
    names: tuple[str, ...]
    action_sizes: tuple[int, ...]
    obs_size: int
    multi: bool
    groups: tuple[np.ndarray, ...] | None = None
    layout: Layout = Layout()

    @classmethod
    def from_setup(cls, setup: Setup, pooled: bool, layout: Layout | None = None) -> BodySet:
        size = setup.padded.observation_size
        groups = tuple(graph_lib.observation_groups(g, size) for g in setup.graphs) \
            if pooled else None
        return cls(setup.batcheds, tuple(e.name for e in setup.envs),
                   tuple(e.action_size for e in setup.envs), size, setup.multi, groups,
                   layout or Layout())

    @property
    def count(self) -> int:
        return len(self.batcheds)

    def begin(self, key: jax.Array, num_envs: int, pool_size: int) -> tuple[Any, Any]:
        """Every body's first states and reset pools (a tuple of each for several)."""
        if not self.multi:
            state, pool = self.batcheds[0].begin(key, num_envs, pool_size)
            return self.layout.batch(state), pool
        keys = jax.random.split(key, self.count)
        pairs = [b.begin(k, num_envs, pool_size) for b, k in zip(self.batcheds, keys)]
        return tuple(self.layout.batch(p[0]) for p in pairs), tuple(p[1] for p in pairs)

    def step(self, state: Any, action: jax.Array, pool: Any) -> Any:
        """One env step of every body; ``action`` has the padded action size. Each device
        steps its own envs (``Layout.local``); the reset pool is replicated."""
        if not self.multi:
            return self.layout.local(self.batcheds[0].step, 2)(
                state, action[..., :self.action_sizes[0]], pool)
        return tuple(self.layout.local(b.step, 2)(s, action[i, ..., :n], p) for i, (b, s, n, p)
                     in enumerate(zip(self.batcheds, state, self.action_sizes, pool)))

    def gather(self, state: Any, field: Callable[[envs.State], jax.Array],
               observation: bool = False) -> jax.Array:
        """``field`` of every body's state, stacked on a leading axis of bodies for several
        (``observation``: padded to the common observation size first)."""
        if not self.multi:
            return field(state)
        fix = (lambda x: graph_lib.pad_observation(x, self.obs_size)) if observation \
            else (lambda x: x)
        return jnp.stack([fix(field(s)) for s in state])

    def obs(self, state: Any) -> jax.Array:
        return self.gather(state, lambda s: s.obs, observation=True)

    def init_stats(self) -> RunningStats:
        one = init_stats(self.obs_size)
        if not self.multi:
            return one
        return jax.tree_util.tree_map(lambda x: jnp.stack([x] * self.count), one)

    def normalize(self, stats: RunningStats, obs: jax.Array, clip: float) -> jax.Array:
        """``obs`` (``(n, O)``, or ``(B, n, O)`` / ``(T, B, n, O)`` for several) through each
        body's normaliser."""
        if not self.multi:
            return normalize(stats, obs, clip)
        return normalize(RunningStats(stats.mean[:, None], stats.var[:, None], stats.count),
                         obs, clip)

    def absorb(self, stats: RunningStats, obs: jax.Array, body_axis: int = 1) -> RunningStats:
        """The statistics updated with raw observations ``obs`` (bodies along ``body_axis``
        for several: 1 for a rollout's ``(T, B, n, O)``, 0 for ``(B, n, O)``)."""
        if not self.multi:
            return self._absorb_one(stats, obs, 0)
        parts = [self._absorb_one(jax.tree_util.tree_map(lambda x, b=b: x[b], stats),
                                  jnp.take(obs, b, axis=body_axis), b)
                 for b in range(self.count)]
        return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *parts)

    def _absorb_one(self, stats: RunningStats, obs: jax.Array, body: int) -> RunningStats:
        stats = update_stats(stats, obs)
        return stats if self.groups is None else pool_stats(stats, self.groups[body])

    def values(self, net: Network, params: Any, obs: jax.Array) -> jax.Array:
        """The value of normalised observations ``(T, n, O)`` or ``(T, B, n, O)``."""
        if not self.multi:
            return net.apply(params, obs)[2]
        return jnp.moveaxis(net.apply(params, jnp.moveaxis(obs, 1, 0))[2], 0, 1)

    def to_batch(self, x: jax.Array) -> jax.Array:
        """A rollout array ``(T, n, ...)`` as ``(T * n, ...)``; for several bodies
        ``(T, B, n, ...)`` as ``(B, T * n, ...)``."""
        if not self.multi:
            return x.reshape((-1,) + x.shape[2:])
        x = jnp.moveaxis(x, 1, 0)
        return x.reshape((x.shape[0], -1) + x.shape[3:])
