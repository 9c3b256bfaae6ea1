"""MJX environments of the NerveNet agents: ``make(name, **overrides)`` and ``names()``."""

from __future__ import annotations

from typing import Any

import mujoco

from nervenet_jax import assets
from nervenet_jax import graph as graph_lib
from nervenet_jax.envs import gym as gym_tasks
from nervenet_jax.envs import host
from nervenet_jax.envs.base import (
    METRIC_KEYS,
    PHYSICS_IMPLS,
    PROFILES,
    MjxEnv,
    PhysicsProfile,
    State,
    apply_profile,
    check_physics_impl,
    pick_physics_impl,
    warp_installed,
)
from nervenet_jax.envs.centipede import Centipede
from nervenet_jax.envs.generic import (
    TASK_OPTIONS,
    Locomotion,
    check_mjcf,
    file_sha256,
    is_mjcf_path,
    load_file,
    observation_spec,
    parse_task,
)
from nervenet_jax.envs.integrate import DEFAULT_RK4_LOOP, RK4_LOOPS
from nervenet_jax.envs.perturb import Perturb, as_perturb, perturb_model
from nervenet_jax.envs.randomize import Randomize, parse_randomize
from nervenet_jax.envs.snake import Snake
from nervenet_jax.envs.walker import Walker
from nervenet_jax.envs.wrappers import AutoReset, Batched, resolve_batch_mode
from nervenet_jax.graph import AgentGraph, ObsSpec

__all__ = ["DEFAULT_RK4_LOOP", "METRIC_KEYS", "PHYSICS_IMPLS", "PROFILES", "RK4_LOOPS",
           "TASK_OPTIONS", "AutoReset", "Batched", "Centipede", "Locomotion", "MjxEnv", "Perturb",
           "PhysicsProfile", "Randomize", "Snake", "State", "Walker", "agent_graph", "check_mjcf",
           "check_physics_impl", "family", "file_sha256", "from_mjcf", "host", "is_mjcf_path",
           "make", "names", "obs_spec", "parse_randomize", "parse_task", "perturb_model",
           "pick_physics_impl", "resolve_batch_mode", "warp_installed"]

_WORD_TO_NUMBER = {w: n for n, w in assets.NUMBER_WORDS.items()}


def names() -> list[str]:
    """Every registered environment name: the NerveNet bodies, then Figure 5.1's Gymnasium
    tasks (``envs/gym.py``, where the ``gymnasium`` package is installed)."""
    try:
        gym_tasks.assets_dir()
        standard = list(gym_tasks.SPECS)
    except ValueError:
        standard = []
    return assets.generated_names() + standard


def family(name: str) -> str:
    """``Centipede``, ``CpCentipede``, ``Snake`` or ``Walker``: agents of one family share node
    kinds; ``Mjcf`` for a body from a file."""
    if is_mjcf_path(name):
        return "Mjcf"
    if name in gym_tasks.SPECS:
        return "Gym"
    for prefix in ("CpCentipede", "Centipede", "Snake", "Walker"):
        if name.startswith(prefix):
            return prefix
    raise ValueError(_unknown(name))


def obs_spec(name: str) -> ObsSpec:
    """The flat observation's layout of ``name``: Centipedes add their bodies' contact forces,
    Walkers keep every position but the root's x."""
    fam = family(name)
    if fam == "Mjcf":
        return observation_spec(load_file(name))
    if fam == "Gym":
        return gym_tasks.SPECS[name].obs
    return ObsSpec(1 if fam == "Walker" else 2, cfrc_ext=fam in ("Centipede", "CpCentipede"))


def agent_graph(name: str, star: bool = False) -> AgentGraph:
    """The agent graph of ``name`` (or of an MJCF file) from its C MuJoCo model (no MJX env
    is built)."""
    if is_mjcf_path(name):
        model = load_file(name)
        return graph_lib.from_mjcf(model, observation_spec(model), star=star, name=name)
    if name in gym_tasks.SPECS:
        return gym_tasks.task_graph(name, graph_lib.from_mjcf(gym_tasks.load(name),
                                                              obs_spec(name), star=star,
                                                              name=name))
    if name not in assets.generated_names():
        raise ValueError(_unknown(name))
    return graph_lib.from_mjcf(mujoco.MjModel.from_xml_string(assets.model_xml(name)),
                               obs_spec(name), star=star, name=name)


def _unknown(name: str) -> str:
    return f"unknown environment {name!r}; known environments: {', '.join(names())}"


def make(name: str, profile: str = "faithful", frame_skip: int | None = None,
         max_steps: int = 1000, integrator: str | None = None, iterations: int | None = None,
         ls_iterations: int | None = None, rk4_loop: str = DEFAULT_RK4_LOOP,
         perturb: Perturb | dict | None = None, randomize: Randomize | str | None = None,
         task: str = "", physics_impl: str = "jax", **overrides: Any) -> MjxEnv:
    """The environment ``name`` (see ``names()``) under a physics ``profile``.

    ``integrator``, ``iterations`` and ``ls_iterations`` override the profile's solver
    settings; ``rk4_loop`` picks how RK4 is stepped (``MjxEnv.rk4_loop``); ``perturb`` (a
    ``Perturb`` or a dict of its fields) scales the body's mass, motor gears or friction;
    ``randomize`` (a ``Randomize`` or its ``--randomize`` text) draws such scales afresh for
    every episode; ``name`` may be an MJCF file (the generic task of ``envs.Locomotion``, its
    options in ``task``); ``physics_impl`` picks MJX's implementation (``PHYSICS_IMPLS``:
    ``warp`` runs MuJoCo Warp's kernels); further keyword arguments override the task's fields
    (e.g. ``survive_bonus``).
    """
    if isinstance(randomize, str):
        randomize = parse_randomize(randomize)
    if max_steps <= 0:
        raise ValueError(f"max_steps must be positive, got {max_steps}")
    limb = as_perturb(perturb).limb
    if limb != 1.0 and (is_mjcf_path(name) or name in gym_tasks.SPECS):
        raise ValueError(f"{name}: a limb-length perturbation needs a body this package "
                         "generates (Centipede, CpCentipede, Snake); scale mass, gear or "
                         "friction instead")
    if is_mjcf_path(name):
        mj_model = load_file(name)
    elif name in gym_tasks.SPECS:
        mj_model = gym_tasks.load(name)
    else:
        if name not in assets.generated_names():
            raise ValueError(_unknown(name))
        mj_model = mujoco.MjModel.from_xml_string(assets.model_xml(name, limb=limb))
    mj_model = apply_profile(mj_model, profile, integrator=integrator, iterations=iterations,
                             ls_iterations=ls_iterations)
    mj_model = perturb_model(mj_model, perturb)
    fam = family(name)
    common = dict(name=name, mj_model=mj_model, max_steps=max_steps, rk4_loop=rk4_loop,
                  randomize=randomize, physics_impl=physics_impl,
                  profile=profile if isinstance(profile, str) else "custom")
    try:
        if fam == "Mjcf":
            options = parse_task(task)
            return Locomotion(frame_skip=frame_skip or options.pop("frame_skip"),
                              obs_spec=observation_spec(mj_model), **common, **options,
                              **overrides)
        if task:
            raise ValueError(f"{name} has its own task; task options apply to an MJCF file")
        if fam == "Gym":  # episodes no longer than Gymnasium's registered limit
            spec = gym_tasks.SPECS[name]
            common["max_steps"] = min(max_steps, spec.max_steps)
            return gym_tasks.GymTask(frame_skip=frame_skip or spec.frame_skip,
                                     obs_spec=obs_spec(name), **common, **overrides)
        if fam == "Walker":
            return Walker(frame_skip=frame_skip or 4, obs_spec=obs_spec(name), **common,
                          **overrides)
        size = _WORD_TO_NUMBER[name[len(fam):]]
        if fam == "Snake":
            return Snake(frame_skip=frame_skip or 4, obs_spec=obs_spec(name),
                         num_pods=size, **common, **overrides)
        return Centipede(frame_skip=frame_skip or 5, obs_spec=obs_spec(name),
                         num_legs=size, **common, **overrides)
    except TypeError as err:
        raise ValueError(f"bad override for {name}: {err}") from None


def from_mjcf(path: str, task: str = "", profile: str = "faithful", max_steps: int = 1000,
              **kwargs: Any) -> MjxEnv:
    """The generic locomotion task (``envs.Locomotion``) on the MJCF file ``path``; ``task``
    its options, e.g. ``"healthy_z=0.2:1.0,max_tilt=0.8,healthy_reward=1"``
    (``TASK_OPTIONS``)."""
    if not is_mjcf_path(str(path)):
        raise ValueError(f"{path}: an MJCF file name ends in .xml")
    return make(str(path), profile=profile, max_steps=max_steps, task=task, **kwargs)
