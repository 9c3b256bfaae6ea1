"""Checkpoints: parameters, observation normaliser, graph description and config in one file.

A checkpoint is a single ``checkpoint.npz`` (NumPy arrays by pytree path plus a JSON ``meta``
entry), written to a temporary file and renamed into place, so an interrupted run never leaves
a half-written checkpoint. Loading rebuilds the network from the stored config and fills it.
Checkpoints written by training also hold the optimiser's state (Adam's moments, the adapted
learning rate and KL coefficient), so that a resumed run goes on where it stopped; those
without it still load (``Checkpoint.optimizer`` is then None). Format 2 stores the config in
its blocks; format 1 (a flat config) still loads. The network template comes from the C MuJoCo
model's graph: loading builds no MJX env and no trainer.
"""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nervenet_jax import envs, factory
from nervenet_jax.config import TrainConfig
from nervenet_jax.ppo import OptimizerState, RunningStats

FILENAME = "checkpoint.npz"
FORMAT_VERSION = 2
READABLE_FORMATS = (1, 2)
# A folder of seeds may name its default seed (the best own-body evaluation) in this file.
SEEDS_FILE = "seeds.json"
OPTIMIZER_PREFIX = "optimizer"


def _is_optimizer_key(key: str) -> bool:
    """Whether an npz entry holds optimiser state (saved under ``optimizer/``)."""
    return key.startswith(OPTIMIZER_PREFIX + "/")


class Checkpoint(NamedTuple):
    config: TrainConfig
    params: Any
    obs_stats: RunningStats
    meta: dict[str, Any]
    optimizer: OptimizerState | None = None


def _path_key(path: tuple) -> str:
    return "/".join(str(getattr(p, "key", getattr(p, "idx", p))) for p in path)


def _flatten(prefix: str, tree: Any) -> dict[str, np.ndarray]:
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {f"{prefix}/{_path_key(path)}": np.asarray(leaf) for path, leaf in leaves}


def save(directory: str | os.PathLike, config: TrainConfig, params: Any,
         obs_stats: RunningStats, graph: dict | None = None,
         optimizer: OptimizerState | None = None, **extra: Any) -> Path:
    """Write ``directory/checkpoint.npz`` atomically (with ``optimizer``, for resuming, when
    given); returns its path."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"format": FORMAT_VERSION, "config": config.to_dict(), "graph": graph, **extra}
    arrays = {**_flatten("params", params), **_flatten("obs_stats", obs_stats._asdict()),
              "meta": np.array(json.dumps(meta))}
    if optimizer is not None:
        arrays.update(_flatten(OPTIMIZER_PREFIX, optimizer._asdict()))
    return _write_atomic(out / FILENAME, arrays)


def _write_atomic(target: Path, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` as an npz at ``target`` through a temporary file in its folder (first
    clearing any that a process killed mid-save left)."""
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    for stale in target.parent.glob(".checkpoint-*.tmp"):  # left by a process killed mid-save
        stale.unlink(missing_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".checkpoint-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(buffer.getvalue())
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return target


def drop_optimizer(path: str | os.PathLike) -> bool:
    """Rewrite a checkpoint without its optimiser state (it still loads; a resume from it starts
    a fresh optimiser state); returns whether there was any to drop."""
    file = resolve(path)
    with np.load(file, allow_pickle=False) as z:
        if not any(map(_is_optimizer_key, z.files)):
            return False
        arrays = {k: z[k] for k in z.files if not _is_optimizer_key(k)}
    _write_atomic(file, arrays)
    return True


def resolve(path: str | os.PathLike) -> Path:
    """The checkpoint file of a run directory, a checkpoint directory or a file path."""
    p = Path(path)
    if p.is_file():
        return p
    for candidate in (p / FILENAME, p / "best" / FILENAME):
        if candidate.is_file():
            return candidate
    seeds = sorted(p.glob(f"seed*/{FILENAME}"))
    if (p / SEEDS_FILE).is_file():  # a shipped folder: its named default seed
        default = p / f"seed{json.loads((p / SEEDS_FILE).read_text())['default']}" / FILENAME
        if default.is_file():
            return default
    if seeds:  # a folder of seeds without best/: the seed with the best training return
        return max(seeds, key=_final_return)
    raise ValueError(f"no checkpoint found at {path} (expected {FILENAME} in it, or a run "
                     "directory written by 'nervenet-jax train')")


def read_meta(file: str | os.PathLike) -> dict[str, Any]:
    """The ``meta`` entry of a checkpoint file alone (no network is built)."""
    with np.load(file, allow_pickle=False) as z:
        return json.loads(str(z["meta"]))


def _final_return(file: Path) -> float:
    try:
        score = read_meta(file).get("final_return")
    except Exception:
        return -math.inf
    return -math.inf if score is None or math.isnan(score) else float(score)


def stored_config(d: dict) -> TrainConfig:
    """The config a checkpoint stored. One written before ``physics_impl`` existed was stepped
    by MJX's JAX implementation, so it says ``jax`` (a resumed run stays on it unless
    ``--physics-impl`` says otherwise), not the ``auto`` a new config defaults to."""
    config = TrainConfig.from_dict(d)
    env = d.get("env") if isinstance(d.get("env"), dict) else d
    return config if "physics_impl" in env else config.replace(physics_impl="jax")


def load(path: str | os.PathLike, xml: str | os.PathLike | None = None) -> Checkpoint:
    """Read a checkpoint; ``ValueError`` if it is missing or not one of ours.

    A checkpoint of an MJCF body (``train --xml``) rebuilds its graph from that file, which
    must be the one it was trained on (its sha256 is recorded); ``xml`` says where the file
    lies now when it moved.
    """
    file = resolve(path)
    try:
        with np.load(file, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays.pop("meta")))
    except Exception as err:
        raise ValueError(f"{file} is not a readable nervenet-jax checkpoint: {err}") from None
    if meta.get("format") not in READABLE_FORMATS:
        raise ValueError(f"{file}: checkpoint format {meta.get('format')} is not supported "
                         f"(this version reads formats {list(READABLE_FORMATS)}); upgrade "
                         "nervenet-jax")
    config = _locate_body(stored_config(meta["config"]), xml, file)
    template = factory.network(config, factory.padded_graph(config)).init(jax.random.PRNGKey(0))
    params = _fill(template, "params", arrays, file)
    stats = RunningStats(**{k: jnp.asarray(arrays[f"obs_stats/{k}"])
                            for k in RunningStats._fields})
    optimizer = None
    if any(map(_is_optimizer_key, arrays)):
        opt_template = OptimizerState(factory.optimizer(config).init(template), jnp.float32(0),
                                      jnp.float32(0))
        optimizer = OptimizerState(**_fill(opt_template._asdict(), OPTIMIZER_PREFIX, arrays, file))
    return Checkpoint(config, params, stats, meta, optimizer)


def _locate_body(config: TrainConfig, xml: str | os.PathLike | None, file: Path) -> TrainConfig:
    """The config with its MJCF body at ``xml`` (when given), the file checked against the
    recorded sha256."""
    name = config.env.name
    if not envs.is_mjcf_path(name):
        if xml is not None:
            raise ValueError(f"{file} was trained on {name}, not on an MJCF file: leave out --xml")
        return config
    if xml is not None:
        name = str(Path(xml).resolve())
        config = config.replace(env=name)
    if not Path(name).is_file():
        raise ValueError(f"{file} was trained on the MJCF file {name}, which is not there: pass "
                         "--xml PATH to where it lies now")
    envs.check_mjcf(name, config.env.xml_sha256)
    return config


def seed_files(path: str | os.PathLike) -> dict[int, Path]:
    """Seed -> checkpoint file of every ``seed<k>/`` of a run directory (empty if none)."""
    return {int(f.parent.name[4:]): f for f in Path(path).glob(f"seed*/{FILENAME}")
            if f.parent.name[4:].isdigit()}


def load_seeds(path: str | os.PathLike, seeds: Sequence[int] | None = None,
               xml: str | os.PathLike | None = None) -> dict[int, Checkpoint]:
    """The per-seed checkpoints of a run directory (``seeds=None``: every ``seed<k>/``);
    ``xml``: where the MJCF file of an ``--xml`` run lies now (see ``load``).

    Raises ``ValueError`` naming what is missing.
    """
    found = seed_files(path)
    if not found:
        raise ValueError(f"{path} holds no seed<k>/{FILENAME}: give a run directory written by "
                         "'nervenet-jax train'")
    wanted = sorted(found) if seeds is None else list(seeds)
    missing = [s for s in wanted if s not in found]
    if missing:
        raise ValueError(f"{path} has no checkpoint for seed(s) {missing}; it has seeds "
                         f"{sorted(found)}")
    return {s: load(found[s], xml) for s in wanted}


def _fill(template: Any, prefix: str, arrays: dict[str, np.ndarray], file: Path) -> Any:
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    filled = []
    for path, leaf in leaves:
        key = f"{prefix}/{_path_key(path)}"
        if key not in arrays or arrays[key].shape != np.shape(leaf):
            raise ValueError(f"{file}: parameter {key} is missing or has the wrong shape; the "
                             "checkpoint does not match its own config")
        filled.append(jnp.asarray(arrays[key]))
    return jax.tree_util.tree_unflatten(treedef, filled)
