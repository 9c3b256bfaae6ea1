"""Shared fixtures: compiled programs are built once per module (MJX compiles are slow on CPU)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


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


os.environ.setdefault("MPLBACKEND", "Agg")
