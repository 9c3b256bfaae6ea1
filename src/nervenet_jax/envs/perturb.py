"""Perturbed bodies (paper section 5.4): heavier or lighter limbs, stronger or weaker motors,
more or less friction, applied to the compiled model before MJX or C MuJoCo sees it; longer or
shorter limbs, written by the body's generator (``assets.model_xml``)."""

from __future__ import annotations

import copy
import math
from typing import NamedTuple

import mujoco


class Perturb(NamedTuple):
    """Scales of a body's physics. ``mass`` scales every body's mass and inertia together (as
    the release's density files do: a uniform density change of geoms that define the
    inertia), ``gear`` every motor's gear (the paper's strength), ``friction`` every geom's
    friction coefficients, ``limb`` the length of every leg (Centipede, CpCentipede: thigh and
    foot) or pod (Snake), the generator's (mass follows the new volume at the same density)."""

    mass: float = 1.0
    gear: float = 1.0
    friction: float = 1.0
    limb: float = 1.0

    def validate(self) -> Perturb:
        for name, value in self._asdict().items():
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"perturbation {name} must be a positive scale, got {value}")
        return self


def as_perturb(perturb: Perturb | dict | None) -> Perturb:
    """``perturb`` as a validated ``Perturb`` (None: no change); unknown fields raise."""
    if perturb is None:
        return Perturb()
    if isinstance(perturb, dict):
        unknown = sorted(set(perturb) - set(Perturb._fields))
        if unknown:
            raise ValueError(f"unknown perturbation {unknown}; choose from {list(Perturb._fields)}")
        perturb = Perturb(**{k: float(v) for k, v in perturb.items()})
    return perturb.validate()


def perturb_model(model: mujoco.MjModel, perturb: Perturb | dict | None) -> mujoco.MjModel:
    """A copy of ``model`` with ``perturb``'s scales of the compiled model applied (the same
    model if none; ``limb`` is the generator's, see ``envs.make``)."""
    p = as_perturb(perturb)._replace(limb=1.0)
    if p == Perturb():
        return model
    model = copy.copy(model)
    model.body_mass[:] = model.body_mass * p.mass
    model.body_inertia[:] = model.body_inertia * p.mass
    model.actuator_gear[:, 0] = model.actuator_gear[:, 0] * p.gear
    model.geom_friction[:] = model.geom_friction * p.friction
    return model
