"""Any body the user brings: a generic locomotion task on an MJCF file (``envs.from_mjcf``).

The task: reward = ``forward_weight`` x the root body's speed along +x + ``healthy_reward``
while healthy - ``ctrl_cost`` x sum(a^2); optionally healthy only while the root's height is in
``healthy_z`` and its tilt from upright below ``max_tilt`` radians (the episode ends outside).
Observation ``[qpos[skip:], qvel]``, ``skip`` hiding the root's position along the ground (2
for a free root, 1 for a root that slides along x, else 0); each node of the graph reads its own
joints' entries. Actions in [-1, 1] map onto each actuator's control range where it has one.
Reset: the model's rest pose and zero velocities plus uniform noise of ``reset_noise``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from nervenet_jax.envs.base import MjxEnv, finite
from nervenet_jax.graph import ObsSpec, load_model
from nervenet_jax.graph.agent import root_body

# --task options: name -> (default, kind); kind "band" takes LOW:HIGH
TASK_OPTIONS: dict[str, tuple[Any, str]] = {
    "forward_weight": (1.0, "float"), "ctrl_cost": (1e-3, "float"),
    "healthy_reward": (0.0, "float"), "healthy_z": (None, "band"), "max_tilt": (None, "float"),
    "reset_noise": (0.1, "float"), "frame_skip": (5, "int"),
}


def is_mjcf_path(name: str) -> bool:
    """Whether an env name is an MJCF file (``--xml``) rather than a built-in body."""
    return name.lower().endswith(".xml")


def file_sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def parse_task(text: str) -> dict[str, Any]:
    """``forward_weight=1,healthy_z=0.2:1.0,max_tilt=0.8`` as task options ('' gives the
    defaults); ``ValueError`` naming ``--task`` for an unknown option or a bad value."""
    out = {k: v for k, (v, _) in TASK_OPTIONS.items()}
    for part in (p.strip() for p in text.split(",") if p.strip()):
        name, sep, value = part.partition("=")
        name = name.strip()
        if name not in TASK_OPTIONS:
            raise ValueError(f"--task: unknown option {name!r}; choose from "
                             f"{sorted(TASK_OPTIONS)}")
        kind = TASK_OPTIONS[name][1]
        try:
            if kind == "band":
                lo, colon, hi = value.partition(":")
                parsed: Any = (float(lo), float(hi))
                if not colon or not parsed[0] < parsed[1]:
                    raise ValueError
            else:
                parsed = int(value) if kind == "int" else float(value)
                if not math.isfinite(parsed):
                    raise ValueError
        except ValueError:
            form = "LOW:HIGH with LOW < HIGH" if kind == "band" else f"an {kind}" \
                if kind == "int" else "a number"
            raise ValueError(f"--task: {part!r} needs {form}") from None
        if not sep:
            raise ValueError(f"--task: {part!r} is not OPTION=VALUE")
        if name in ("frame_skip",) and parsed < 1 or name in ("reset_noise", "ctrl_cost") \
                and parsed < 0 or name == "max_tilt" and parsed <= 0:
            raise ValueError(f"--task: {name} cannot be {value}")
        out[name] = parsed
    return out


def observation_spec(model: mujoco.MjModel) -> ObsSpec:
    """Hide the root's position along the ground: x and y of a free root, x of a sliding
    one."""
    root = root_body(model)
    if root == 0 or model.body_jntnum[root] == 0:
        return ObsSpec(0, cfrc_ext=False)
    j = int(model.body_jntadr[root])
    kind = int(model.jnt_type[j])
    if kind == int(mujoco.mjtJoint.mjJNT_FREE):
        return ObsSpec(2, cfrc_ext=False)
    if kind == int(mujoco.mjtJoint.mjJNT_SLIDE) and int(model.jnt_qposadr[j]) == 0 \
            and abs(model.jnt_axis[j][0]) > 0.99:
        return ObsSpec(1, cfrc_ext=False)
    return ObsSpec(0, cfrc_ext=False)


@dataclasses.dataclass(frozen=True, eq=False)
class Locomotion(MjxEnv):
    """The generic locomotion task on a user's MJCF (see the module docstring)."""

    forward_weight: float = 1.0
    ctrl_cost: float = 1e-3
    healthy_reward: float = 0.0
    healthy_z: tuple[float, float] | None = None
    max_tilt: float | None = None
    reset_noise: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        m = self.mj_model
        object.__setattr__(self, "root", root_body(m))
        limited = np.asarray(m.actuator_ctrllimited, bool)
        lo = np.where(limited, m.actuator_ctrlrange[:, 0], -1.0).astype(np.float32)
        hi = np.where(limited, m.actuator_ctrlrange[:, 1], 1.0).astype(np.float32)
        object.__setattr__(self, "ctrl_low", lo)
        object.__setattr__(self, "ctrl_high", hi)

    root: int = dataclasses.field(init=False, default=0)
    ctrl_low: np.ndarray = dataclasses.field(init=False, default=None, repr=False)
    ctrl_high: np.ndarray = dataclasses.field(init=False, default=None, repr=False)

    def ctrl_of(self, action):
        """Actions in [-1, 1] onto each actuator's control range (numpy or jax arrays)."""
        return self.ctrl_low + (action + 1.0) * 0.5 * (self.ctrl_high - self.ctrl_low)

    def _obs(self, data: mjx.Data) -> jax.Array:
        return jnp.concatenate([data.qpos[self.obs_spec.qpos_skip:], data.qvel])

    def _x_progress(self, data: mjx.Data) -> jax.Array:
        return data.xpos[self.root, 0]

    def _healthy(self, data: mjx.Data) -> jax.Array:
        ok = finite(data.qpos, data.qvel)
        if self.healthy_z is not None:
            z = data.xpos[self.root, 2]
            ok = ok & (z > self.healthy_z[0]) & (z < self.healthy_z[1])
        if self.max_tilt is not None:
            q = data.xquat[self.root]
            up = 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)  # the body's z axis against the world's
            ok = ok & (jnp.arccos(jnp.clip(up, -1.0, 1.0)) < self.max_tilt)
        return ok

    def _reward(self, data, action, x_before, x_after):
        forward = self.forward_weight * (x_after - x_before) / self.dt
        ctrl = self.ctrl_cost * jnp.sum(jnp.square(action))
        alive = self.healthy_reward * self._healthy(data).astype(jnp.float32)
        return forward + alive - ctrl, {"forward_reward": forward, "ctrl_cost": ctrl,
                                        "contact_cost": jnp.zeros(())}

    def _terminated(self, data: mjx.Data) -> jax.Array:
        if self.healthy_z is None and self.max_tilt is None:
            return jnp.zeros((), bool)
        return ~self._healthy(data)

    def sample_initial(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        k1, k2 = jax.random.split(key)
        m, eps = self.mj_model, self.reset_noise
        qpos = jnp.asarray(m.qpos0, jnp.float32) + jax.random.uniform(
            k1, (m.nq,), minval=-eps, maxval=eps)
        return qpos, jax.random.uniform(k2, (m.nv,), minval=-eps, maxval=eps)


def load_file(path: str) -> mujoco.MjModel:
    """The compiled model of an MJCF file, ``ValueError`` in one line if it does not compile
    or has no actuators."""
    model = load_model(str(path))
    if model.nu == 0:
        raise ValueError(f"{path}: the model has no actuators; NerveNet needs at least one motor")
    return model


def check_mjcf(path: str, sha256: str = "") -> None:
    """``ValueError`` in one line if the MJCF file ``path`` is missing, does not compile, has no
    actuators, or (``sha256`` given) is not the file a checkpoint was trained on."""
    if not Path(path).is_file():
        raise ValueError(f"--xml: MJCF file not found: {path}")
    load_file(path)
    if sha256 and file_sha256(path) != sha256:
        raise ValueError(f"--xml: {path} is not the file this run was trained on (its sha256 "
                         f"differs from {sha256[:12]}...); give the original file")
