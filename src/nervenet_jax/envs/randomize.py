"""Domain randomisation: each environment of a batch gets its own body physics, drawn at every
reset from given ranges and fixed for the episode, inside the one XLA program.

The scales act as ``envs.Perturb``'s do (mass and inertia together, motor gears, friction),
applied to the MJX model within the vmapped step, so under ``vmap`` the model's fields are
batched per environment (MuJoCo Playground's randomisation does the same through the
model's ``in_axes``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from mujoco import mjx

FIELDS = ("mass", "gear", "friction")


class Randomize(NamedTuple):
    """Ranges ``(low, high)`` of the physics scales drawn per episode (None: not drawn)."""

    mass: tuple[float, float] | None = None
    gear: tuple[float, float] | None = None
    friction: tuple[float, float] | None = None

    def ranges(self) -> dict[str, tuple[float, float]]:
        return {k: v for k, v in self._asdict().items() if v is not None}

    def text(self) -> str:
        """The ``--randomize`` form, e.g. ``mass=0.75:1.25,gear=0.8:1.2``."""
        return ",".join(f"{k}={lo:g}:{hi:g}" for k, (lo, hi) in self.ranges().items())


def parse_randomize(text: str) -> Randomize | None:
    """``mass=0.75:1.25,gear=0.8:1.2,friction=0.5:1.5`` as a ``Randomize`` ('' gives None);
    ``ValueError`` for an unknown field, an empty or inverted range, or a scale not above 0."""
    if not text.strip():
        return None
    ranges: dict[str, tuple[float, float]] = {}
    for part in text.split(","):
        name, sep, span = part.partition("=")
        name = name.strip()
        if name not in FIELDS:
            raise ValueError(f"--randomize: unknown field {name!r}; choose from {list(FIELDS)} "
                             "(e.g. mass=0.75:1.25,gear=0.8:1.2)")
        lo_text, colon, hi_text = span.partition(":")
        try:
            lo, hi = float(lo_text), float(hi_text)
        except ValueError:
            raise ValueError(f"--randomize: {part!r} is not FIELD=LOW:HIGH "
                             "(e.g. mass=0.75:1.25)") from None
        if not (sep and colon) or not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"--randomize: {part!r} is not FIELD=LOW:HIGH (e.g. mass=0.75:1.25)")
        if lo <= 0:
            raise ValueError(f"--randomize: {name} scales must be above 0, got {lo:g}")
        if hi <= lo:
            raise ValueError(f"--randomize: the {name} range {lo:g}:{hi:g} is empty or inverted; "
                             "give LOW < HIGH")
        if name in ranges:
            raise ValueError(f"--randomize names {name} twice")
        ranges[name] = (lo, hi)
    return Randomize(**ranges)


def draw(randomize: Randomize, key: jax.Array) -> dict[str, jax.Array]:
    """One episode's scales, uniform in each range."""
    ranges = randomize.ranges()
    keys = jax.random.split(key, len(FIELDS))
    return {name: jax.random.uniform(keys[FIELDS.index(name)], (), minval=lo, maxval=hi)
            for name, (lo, hi) in ranges.items()}


def scaled_model(model: mjx.Model, scales: dict[str, jax.Array]) -> mjx.Model:
    """``model`` with ``scales`` applied as ``envs.perturb_model`` applies a ``Perturb``."""
    changes = {}
    if "mass" in scales:
        changes["body_mass"] = model.body_mass * scales["mass"]
        changes["body_inertia"] = model.body_inertia * scales["mass"]
    if "gear" in scales:
        changes["actuator_gear"] = model.actuator_gear.at[:, 0].multiply(scales["gear"])
    if "friction" in scales:
        changes["geom_friction"] = model.geom_friction * scales["friction"]
    return model.replace(**changes) if changes else model


def no_scales(randomize: Randomize | None) -> dict[str, jax.Array]:
    """Unit scales of the randomised fields (what a state starts with before any draw)."""
    return {} if randomize is None else {k: jnp.ones(()) for k in randomize.ranges()}
