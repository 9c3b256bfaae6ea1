"""Shared fixtures: compiled programs are built once per module (MJX compiles are slow on CPU)."""

from __future__ import annotations

import functools
import os
from pathlib import Path

# Off-screen rendering (tests/test_render.py): MuJoCo picks its OpenGL platform at its first
# import, which may come before nervenet_jax's (which makes the same choice).
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

import jax
import pytest

ROOT = Path(__file__).resolve().parents[1]
# For the programs a test runs only a few steps of: XLA's CPU backend without LLVM's
# optimisation passes compiles a quarter to a third faster (CpCentipedeSix's step 52 -> 40 s, a
# tiny vmapped training program 62 -> 40 s) but runs slower (a 40k-step training test 56 -> 94 s),
# so training runs of real length keep the default.
QUICK_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def gymnasium_assets() -> Path | None:
    try:
        import gymnasium
    except ImportError:
        return None
    path = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets"
    return path if path.is_dir() else None


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def quick_jit():
    """``jax.jit`` for programs that run briefly: cheaper to compile, slower to run."""
    return functools.partial(jax.jit, compiler_options=QUICK_COMPILE)


os.environ.setdefault("MPLBACKEND", "Agg")
