"""RK4 with its four force evaluations in one rolled loop: the ``faithful`` physics compiled once.

Under RK4, ``mjx.step`` evaluates MJX's forward dynamics (collisions, the constraint solver
with its 100 iterations) once before the integrator and three times inside it, in a stage loop
MJX unrolls: XLA compiles the forward dynamics four times. ``rk4_step`` evaluates all four
stages in one ``lax.scan`` that is not unrolled, so they compile once. The arithmetic is MJX's
own (the same tableau, the same final advance and warm start); ``tests/test_envs.py`` checks
the two agree step by step.

It calls MJX internals (``mujoco.mjx._src.forward``), and follows the installed MJX where its
RK4 changed: MJX 4.2 corrects the stage velocities of free and ball joints
(Runge-Kutta-Munthe-Kaas), skips sensors inside the stages, and keeps the combined acceleration
and the first stage's actuator lengths in the stepped data; MJX 3.17 does none of these. The
parity test is what notices if they change again. Sensors are not evaluated, so models with
sensors are refused: use ``rk4_loop="mjx"`` there.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import forward as mjx_forward
from mujoco.mjx._src import scan as mjx_scan
from mujoco.mjx._src.types import JointType

RK4_LOOPS = ("mjx", "rolled")
DEFAULT_RK4_LOOP = "rolled"  # the one place the default is written
# Stage i starts from the step's state moved by _STAGE_A[i] x dt along stage i-1's slope
# (stage 0 is the state itself) and is weighted by _STAGE_B[i] in the step.
_STAGE_A = np.array([0.0, 0.5, 0.5, 1.0])
_STAGE_B = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0
# MJX 4.2's RK4 (``_rk_correct_vel`` and ``_forward(skip_sensor=...)`` came with it); without
# them, MJX 3.17's.
_RKMK = hasattr(mjx_forward, "_rk_correct_vel") and hasattr(mjx_forward, "_forward")


def _stage_forward(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """MJX's forward dynamics of one RK4 stage (the model has no sensors to skip)."""
    if _RKMK:
        return mjx_forward._forward(m, d, skip_sensor=True)
    return mjx_forward.forward(m, d)


def rolled_rk4_problem(model: mujoco.MjModel) -> str | None:
    """Why ``rk4_step`` cannot stand in for ``mjx.step`` on ``model`` (None: it can)."""
    if model.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4:
        return "the model does not integrate with RK4"
    if model.nsensor:
        return (f"the model has {model.nsensor} sensors, which the rolled RK4 loop does not "
                "evaluate")
    return None


def rk4_step(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """One RK4 physics step of ``d`` (as ``mjx.step`` under RK4), forward dynamics compiled once.

    ``m`` must use RK4, the JAX implementation and no sensors (``rolled_rk4_problem``).
    """
    dt = m.opt.timestep
    d0 = d
    has_rotation = _RKMK and any(t in (JointType.FREE, JointType.BALL) for t in m.jnt_type)

    def integrate(*args):
        return mjx_forward._integrate_pos(*args, dt=dt)

    def correct(*args):
        return mjx_forward._rk_correct_vel(*args, dt=dt)

    def stage(carry, x):
        sums, slope, first_length, d = carry
        first, a, b, t = x
        dqvel, dqacc, dact_dot = (a * s for s in slope)
        qpos = mjx_scan.flat(m, integrate, "jqv", "q", m.jnt_type, d0.qpos, dqvel)
        d = d.replace(qpos=jnp.where(first, d0.qpos, qpos), qvel=d0.qvel + dqacc * dt,
                      act=d0.act + dact_dot * dt, time=t)
        d = _stage_forward(m, d)
        kqvel = d.qvel
        if has_rotation:  # the stage's angular velocities as rotation-vector rates
            corrected = mjx_scan.flat(m, correct, "jvv", "v", m.jnt_type, kqvel, dqvel)
            kqvel = jnp.where(first, kqvel, corrected)
        slope = (kqvel, d.qacc, d.act_dot)
        sums = jax.tree_util.tree_map(lambda s, k: s + b * k, sums, slope)
        first_length = jnp.where(first, d.actuator_length, first_length)
        return (sums, slope, first_length, d), None

    zeros = jax.tree_util.tree_map(jnp.zeros_like, (d.qvel, d.qacc, d.act_dot))
    stages = (jnp.arange(4) == 0, jnp.asarray(_STAGE_A, d.qvel.dtype),
              jnp.asarray(_STAGE_B, d.qvel.dtype), d.time + jnp.asarray(_STAGE_A) * dt)
    (sums, _, first_length, d1), _ = jax.lax.scan(
        stage, (zeros, zeros, d.actuator_length, d), stages, unroll=1)
    qvel, qacc, act_dot = sums
    d = d1.replace(qpos=d0.qpos, qvel=d0.qvel, act=d0.act, time=d0.time)
    if not _RKMK:  # MJX 3.17: the last stage's accelerations and lengths stay in the data
        return mjx_forward._advance(m, d, act_dot, qacc, qvel)
    return mjx_forward._advance(m, d.replace(actuator_length=first_length), act_dot, qacc,
                                qvel).replace(qacc=qacc, qacc_warmstart=d1.qacc)
