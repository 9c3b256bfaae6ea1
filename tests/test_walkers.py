"""The Walker task set: each generated model held to the original release's facts, the task
(observation, reward, alive band) and MJX against C MuJoCo."""

import json
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from nervenet_jax import assets, envs

FACTS = json.loads((Path(__file__).parent / "data" / "walker_facts.json").read_text())


@pytest.mark.parametrize("name", assets.WALKER_NAMES)
def test_generated_walker_is_the_original_body(name):
    """Sizes, masses, inertias, gears, joint ranges, geoms at rest: as MuJoCo 2.3.3 compiled
    the release's global-coordinate file (experiments/walker_facts.py)."""
    ref = FACTS[name]
    m = mujoco.MjModel.from_xml_string(assets.walker_xml(name))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert (m.nq, m.nv, m.nu, m.nbody, m.nsite) == (ref["nq"], ref["nv"], ref["nu"],
                                                    ref["nbody"], ref["nsite"])
    assert [m.joint(i).name for i in range(m.njnt)] == ref["joints"]
    assert m.opt.timestep == ref["timestep"] and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    close = {"atol": 1e-5, "rtol": 1e-5}
    np.testing.assert_allclose(m.body_mass.sum(), ref["total_mass"], **close)
    for field, ours in [("body_mass", m.body_mass), ("body_inertia", m.body_inertia),
                        ("gear", m.actuator_gear[:, 0]), ("jnt_range", m.jnt_range),
                        ("jnt_axis", m.jnt_axis), ("dof_damping", m.dof_damping),
                        ("dof_armature", m.dof_armature), ("geom_size", m.geom_size),
                        ("geom_friction", m.geom_friction), ("geom_xpos", d.geom_xpos),
                        ("site_xpos", d.site_xpos)]:
        np.testing.assert_allclose(np.reshape(ours, np.shape(ref[field])), ref[field],
                                   err_msg=field, **close)


def test_walkers_are_registered_with_their_observation():
    for name in assets.WALKER_NAMES:
        assert name in envs.names() and envs.family(name) == "Walker"
        g = envs.agent_graph(name)
        m = mujoco.MjModel.from_xml_string(assets.walker_xml(name))
        assert g.observation_size == 2 * m.nq - 1 and g.action_size == m.nu
        assert g.node_kinds[0] == "root" and len(g.node_joints[0]) == 3  # rootx, rootz, rooty


@pytest.fixture(scope="module")
def hopper(quick_jit):
    env = envs.make("WalkerHopper", max_steps=5, profile="fast")  # Euler compiles faster
    return env, quick_jit(env.reset), quick_jit(env.step)


def test_hopper_task_against_c_mujoco(hopper):
    """Observation, reward and the step itself against C MuJoCo from the same state."""
    env, reset, step = hopper
    s = reset(jax.random.PRNGKey(0))
    assert np.abs(np.asarray(s.data.qpos) - env.mj_model.qpos0).max() <= 0.005 + 1e-6
    rng = np.random.default_rng(0)
    m = env.mj_model
    for _ in range(4):
        action = rng.uniform(-1, 1, env.action_size).astype(np.float32)
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:], d.ctrl[:] = np.asarray(s.data.qpos), np.asarray(s.data.qvel), action
        x0 = d.qpos[0]
        mujoco.mj_step(m, d, nstep=4)
        reward = (d.qpos[0] - x0) / (4 * m.opt.timestep) + 1.0 - 1e-3 * np.sum(action ** 2)
        obs = np.concatenate([d.qpos[1:], np.clip(d.qvel, -10, 10)])
        s = step(s, jnp.asarray(action))
        np.testing.assert_allclose(np.asarray(s.data.qpos), d.qpos, atol=2e-3)
        np.testing.assert_allclose(np.asarray(s.obs), obs, atol=5e-2)
        assert abs(float(s.reward) - reward) < 0.05, (float(s.reward), reward)


def test_alive_bands_end_episodes(hopper):
    env, reset, step = hopper
    s = reset(jax.random.PRNGKey(1))
    low = s.data.replace(qpos=s.data.qpos.at[1].set(-0.6))  # rootz: the torso at 0.65 m
    assert bool(step(s.replace(data=low), jnp.zeros(env.action_size)).terminated)
    tilted = s.data.replace(qpos=s.data.qpos.at[2].set(0.5))  # rooty past 0.2 rad
    assert bool(step(s.replace(data=tilted), jnp.zeros(env.action_size)).terminated)
    assert not bool(step(s, jnp.zeros(env.action_size)).terminated)
    # the Wolf's band reads its sites (head tip above 1.2 m, torso ends above 0.7 m)
    wolf = envs.make("WalkerWolf", profile="fast")
    d = mujoco.MjData(wolf.mj_model)
    mujoco.mj_forward(wolf.mj_model, d)
    rest = SimpleNamespace(qpos=jnp.asarray(d.qpos), qvel=jnp.asarray(d.qvel),
                           site_xpos=jnp.asarray(d.site_xpos))
    assert not bool(wolf._terminated(rest))
    fallen = SimpleNamespace(**dict(vars(rest), site_xpos=rest.site_xpos.at[2, 2].set(1.0)))
    assert bool(wolf._terminated(fallen))
