"""MJX environments of the NerveNet agents: ``make(name, **overrides)`` and ``names()``."""

from __future__ import annotations

from typing import Any

import mujoco

from nervenet_jax import assets
from nervenet_jax.envs import host
from nervenet_jax.envs.base import (
    METRIC_KEYS,
    PROFILES,
    MjxEnv,
    PhysicsProfile,
    State,
    apply_profile,
)
from nervenet_jax.envs.centipede import Centipede
from nervenet_jax.envs.integrate import DEFAULT_RK4_LOOP, RK4_LOOPS
from nervenet_jax.envs.perturb import Perturb, perturb_model
from nervenet_jax.envs.snake import Snake
from nervenet_jax.envs.walker import Walker
from nervenet_jax.envs.wrappers import AutoReset, Batched, resolve_batch_mode
from nervenet_jax.graph import AgentGraph, ObsSpec, from_mjcf

__all__ = ["AutoReset", "Batched", "Centipede", "DEFAULT_RK4_LOOP", "METRIC_KEYS", "MjxEnv",
           "PROFILES", "Perturb", "PhysicsProfile", "RK4_LOOPS", "Snake", "State", "Walker",
           "agent_graph", "family", "host", "make", "names", "obs_spec", "perturb_model",
           "resolve_batch_mode"]

_WORD_TO_NUMBER = {w: n for n, w in assets.NUMBER_WORDS.items()}


def names() -> list[str]:
    """Every registered environment name."""
    return list(assets.all_models())


def family(name: str) -> str:
    """``Centipede``, ``CpCentipede``, ``Snake`` or ``Walker``: agents of one family share node
    kinds."""
    for prefix in ("CpCentipede", "Centipede", "Snake", "Walker"):
        if name.startswith(prefix):
            return prefix
    raise ValueError(_unknown(name))


def obs_spec(name: str) -> ObsSpec:
    """The flat observation's layout of ``name``: Centipedes add their bodies' contact forces,
    Walkers keep every position but the root's x."""
    fam = family(name)
    return ObsSpec(1 if fam == "Walker" else 2, cfrc_ext=fam in ("Centipede", "CpCentipede"))


def agent_graph(name: str, star: bool = False) -> AgentGraph:
    """The agent graph of ``name`` from its C MuJoCo model (no MJX env is built)."""
    models = assets.all_models()
    if name not in models:
        raise ValueError(_unknown(name))
    return from_mjcf(mujoco.MjModel.from_xml_string(models[name]), obs_spec(name), star=star,
                     name=name)


def _unknown(name: str) -> str:
    return f"unknown environment {name!r}; known environments: {', '.join(names())}"


def make(name: str, profile: str = "faithful", frame_skip: int | None = None,
         max_steps: int = 1000, integrator: str | None = None, iterations: int | None = None,
         ls_iterations: int | None = None, rk4_loop: str = DEFAULT_RK4_LOOP,
         perturb: Perturb | dict | None = None, **overrides: Any) -> MjxEnv:
    """The environment ``name`` (see ``names()``) under a physics ``profile``.

    ``integrator``, ``iterations`` and ``ls_iterations`` override the profile's solver
    settings; ``rk4_loop`` picks how RK4 is stepped (``MjxEnv.rk4_loop``); ``perturb`` (a
    ``Perturb`` or a dict of its fields) scales the body's mass, motor gears or friction;
    further keyword arguments override the task's fields (e.g. ``survive_bonus``).
    """
    models = assets.all_models()
    if name not in models:
        raise ValueError(_unknown(name))
    if max_steps <= 0:
        raise ValueError(f"max_steps must be positive, got {max_steps}")
    mj_model = mujoco.MjModel.from_xml_string(models[name])
    mj_model = apply_profile(mj_model, profile, integrator=integrator, iterations=iterations,
                             ls_iterations=ls_iterations)
    mj_model = perturb_model(mj_model, perturb)
    fam = family(name)
    common = dict(name=name, mj_model=mj_model, max_steps=max_steps, rk4_loop=rk4_loop,
                  profile=profile if isinstance(profile, str) else "custom")
    try:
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
