"""One training program over several devices: a ``Layout`` (a device mesh and what lies on it).

The mesh has two axes, ``runs`` and ``envs``. Seeds trained together (the vmapped runs axis)
are split over ``runs``; each run's environment batch is split over ``envs``. Parameters,
optimiser state and observation statistics are replicated. The physics step of each body runs
inside ``jax.shard_map`` (every device steps its own environments, no communication); the
policy, GAE and the PPO update are written for the whole batch and partitioned by XLA from the
sharding of their inputs, so a minibatch mean is a mean over every device's steps and the same
key trains the same run on one device and on N, up to float rounding.

With several processes (``initialize``, one per host), ``jax.devices()`` lists every host's
devices and the mesh spans all of them.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

RUNS, ENVS = "runs", "envs"

# jax.distributed.initialize's arguments, read from these variables when set (--coordinator,
# --num-processes, --process-id override them).
DISTRIBUTED_ENV = {"coordinator_address": "NERVENET_JAX_COORDINATOR",
                   "num_processes": "NERVENET_JAX_NUM_PROCESSES",
                   "process_id": "NERVENET_JAX_PROCESS_ID"}


def available(backend: str | None = None) -> int:
    """The devices a run may use: every accelerator of every process, 1 on CPU (where
    ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` makes N, for tests)."""
    backend = backend or jax.default_backend()
    return jax.device_count(backend)


def resolve(devices: int, backend: str | None = None) -> int:
    """``devices`` (0: all accelerators, 1 on CPU) as a count."""
    backend = backend or jax.default_backend()
    if devices > 0:
        return devices
    return 1 if backend == "cpu" else available(backend)


def split(devices: int, runs: int, num_envs: int, vmapped: bool) -> tuple[int, int]:
    """The mesh's shape ``(runs, envs)`` for ``devices`` devices, ``runs`` seeds trained together
    and ``num_envs`` envs per run: as many devices as possible on the runs axis (whole runs per
    device need no communication), the rest on the envs axis. Runs are only split when they
    are vmapped (``lax.map`` runs them one after another). Raises ``ValueError`` saying what to
    change when ``num_envs`` does not divide among the envs axis's devices."""
    r = math.gcd(devices, runs) if vmapped else 1
    e = devices // r
    if num_envs % e:
        raise ValueError(f"--devices {devices}: {num_envs} envs per seed do not split over "
                         f"{e} devices ({runs} seed(s) take {r} device(s) of the mesh); give "
                         f"--num-envs a multiple of {e}")
    return r, e


@dataclasses.dataclass(frozen=True, eq=False)
class Layout:
    """A mesh of ``(runs, envs)`` devices, or none (``mesh=None``: one device, no sharding)."""

    mesh: Mesh | None = None

    @classmethod
    def make(cls, devices: int, runs: int, num_envs: int, vmapped: bool) -> Layout:
        """The layout of ``devices`` devices (0: all, see ``resolve``) for ``runs`` seeds of
        ``num_envs`` envs each; one device gives ``Layout()``. Raises ``ValueError`` when more
        devices are asked for than there are, or the batch does not divide."""
        n = resolve(devices)
        have = available()
        if n > have:
            raise ValueError(f"--devices {n}: this machine has {have} "
                             f"{jax.default_backend()} device(s); ask for at most {have}")
        if n == 1:
            return cls()
        r, e = split(n, runs, num_envs, vmapped)
        grid = np.asarray(jax.devices()[:n]).reshape(r, e)
        return cls(Mesh(grid, (RUNS, ENVS)))

    @property
    def devices(self) -> int:
        return 1 if self.mesh is None else self.mesh.size

    @property
    def runs_axis(self) -> str | None:
        """The mesh axis vmapped runs lie on (``jax.vmap``'s ``spmd_axis_name``), if split."""
        return RUNS if self.mesh is not None and self.mesh.shape[RUNS] > 1 else None

    @property
    def env_shards(self) -> int:
        return 1 if self.mesh is None else self.mesh.shape[ENVS]

    def _mesh(self) -> Any:
        """The mesh as seen where it is traced: inside ``over_runs`` the runs axis is manual
        (JAX's context mesh), elsewhere the whole concrete mesh."""
        inside = jax.sharding.get_abstract_mesh()
        return inside if not inside.empty and inside.manual_axes else self.mesh

    def over_runs(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` (vmapped over a leading axis of runs in every argument and output) run by
        each group of the runs axis on its own runs; ``fn`` itself when runs are not split."""
        if self.runs_axis is None:
            return fn
        return jax.shard_map(fn, mesh=self.mesh, in_specs=PartitionSpec(RUNS),
                             out_specs=PartitionSpec(RUNS), axis_names={RUNS}, check_vma=False)

    def describe(self) -> dict[str, int]:
        """The mesh as a record's ``devices`` entries."""
        if self.mesh is None:
            return {"devices": 1, "runs_shards": 1, "env_shards": 1}
        return {"devices": self.devices, "runs_shards": self.mesh.shape[RUNS],
                "env_shards": self.mesh.shape[ENVS]}

    def batch(self, tree: Any, axis: int = 0) -> Any:
        """``tree``'s arrays constrained to lie split along ``axis`` (a run's env batch)
        over the envs axis; a no-op on one device."""
        if self.mesh is None:
            return tree

        def place(x: jax.Array) -> jax.Array:
            if x.ndim <= axis:
                return x
            spec = PartitionSpec(*([None] * axis + [ENVS]))
            return jax.lax.with_sharding_constraint(x, NamedSharding(self._mesh(), spec))

        return jax.tree_util.tree_map(place, tree)

    def local(self, fn: Callable[..., Any], batched: int) -> Callable[..., Any]:
        """``fn`` run on each device's own slice of its first ``batched`` arguments (leading
        axis: the env batch) with the others replicated, its outputs split the same way: the
        physics of a batch of envs, with no communication. ``fn`` itself on one device."""
        if self.mesh is None or self.env_shards == 1:
            return fn

        def call(*args: Any) -> Any:
            specs = tuple(PartitionSpec(ENVS) if i < batched else PartitionSpec()
                          for i in range(len(args)))
            return jax.shard_map(fn, mesh=self._mesh(), in_specs=specs,
                                 out_specs=PartitionSpec(ENVS), axis_names={ENVS},
                                 check_vma=False)(*args)

        return call


def to_host(tree: Any) -> Any:
    """``tree``'s arrays as numpy arrays on this host; of several processes, each gets the
    whole arrays (``process_allgather``), so every process sees every run's metrics."""
    if jax.process_count() == 1:
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


def barrier(name: str, timeout_s: int = 3600) -> None:
    """Wait until every process of the run gets here (a no-op for one process). The processes
    compile in their own time; the first collective after a compile must not wait long for
    the slowest of them (gloo gives up after 30 s), so the run meets here first, through
    the coordination service, which waits ``timeout_s``."""
    if jax.process_count() == 1:
        return
    from jax._src import distributed

    client = distributed.global_state.client
    if client is None:
        return
    client.wait_at_barrier(name, timeout_in_ms=timeout_s * 1000)


def add_distributed_flags(p: Any) -> None:
    """``--coordinator``, ``--num-processes`` and ``--process-id`` (``initialize``) on parser
    or argument group ``p``."""
    p.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="train one run over several processes (hosts): the address of "
                   f"process 0 (default ${DISTRIBUTED_ENV['coordinator_address']}; unset: one "
                   "process)")
    p.add_argument("--num-processes", type=int, default=None, metavar="N",
                   help=f"processes of the run (default ${DISTRIBUTED_ENV['num_processes']})")
    p.add_argument("--process-id", type=int, default=None, metavar="K",
                   help=f"this process's index, 0 .. N-1 (default "
                   f"${DISTRIBUTED_ENV['process_id']})")


def initialize(coordinator: str | None = None, num_processes: int | None = None,
               process_id: int | None = None) -> bool:
    """Join a run of several processes (hosts) through ``jax.distributed.initialize``.

    Arguments not given are read from ``$NERVENET_JAX_COORDINATOR`` (``host:port`` of process
    0), ``$NERVENET_JAX_NUM_PROCESSES`` and ``$NERVENET_JAX_PROCESS_ID``. Returns False (and
    does nothing) when no coordinator is named: a run of one process.
    """
    coordinator = coordinator or os.environ.get(DISTRIBUTED_ENV["coordinator_address"])
    if not coordinator:
        return False
    if num_processes is None:
        num_processes = _env_int("num_processes")
    if process_id is None:
        process_id = _env_int("process_id")
    if num_processes is None or process_id is None:
        raise ValueError("a run of several processes needs --num-processes and --process-id "
                         f"(or ${DISTRIBUTED_ENV['num_processes']} and "
                         f"${DISTRIBUTED_ENV['process_id']}) beside --coordinator")
    if not 0 <= process_id < num_processes:
        raise ValueError(f"--process-id {process_id} must lie in 0 .. {num_processes - 1}")
    # CPU processes exchange through gloo; accelerators ignore this setting. (Asking which
    # backend is present would start JAX, after which it cannot join a distributed run.)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                               process_id=process_id)
    return True


def _env_int(name: str) -> int | None:
    value = os.environ.get(DISTRIBUTED_ENV[name])
    if value is None:
        return None
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"${DISTRIBUTED_ENV[name]} must be an integer, got {value!r}") from None
