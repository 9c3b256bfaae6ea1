"""Perturbed bodies reach the physics, and the robustness sweep of a shipped agent."""

import json

import mujoco
import numpy as np
import pytest

from nervenet_jax import envs
from nervenet_jax.cli import main


def _x_after(model: mujoco.MjModel, ctrl: float, steps: int = 40) -> float:
    d = mujoco.MjData(model)
    d.ctrl[:] = ctrl
    mujoco.mj_step(model, d, nstep=steps)
    return float(np.abs(d.qpos[3:]).sum())  # how far the joints turned


def test_perturbations_scale_the_model_and_reach_the_physics():
    base = envs.make("SnakeThree", profile="fast").mj_model
    heavy = envs.make("SnakeThree", profile="fast", perturb={"mass": 2.0}).mj_model
    strong = envs.make("SnakeThree", profile="fast", perturb=envs.Perturb(gear=2.0)).mj_model
    slippery = envs.make("CentipedeFour", perturb={"friction": 0.5}).mj_model
    np.testing.assert_allclose(heavy.body_mass, 2 * base.body_mass)
    np.testing.assert_allclose(heavy.body_inertia, 2 * base.body_inertia)
    np.testing.assert_allclose(strong.actuator_gear[:, 0], 2 * base.actuator_gear[:, 0])
    np.testing.assert_allclose(slippery.geom_friction,
                               0.5 * envs.make("CentipedeFour").mj_model.geom_friction)
    # under the same action a stronger motor turns the joints further, a heavier body less
    moved = {name: _x_after(m, 0.5) for name, m in
             (("base", base), ("heavy", heavy), ("strong", strong))}
    assert moved["strong"] > moved["base"] > moved["heavy"], moved
    # and the MJX env sees the same model
    env = envs.make("SnakeThree", profile="fast", perturb={"gear": 2.0})
    np.testing.assert_allclose(np.asarray(env.mjx_model.actuator_gear[:, 0]),
                               strong.actuator_gear[:, 0])
    with pytest.raises(ValueError, match="positive"):
        envs.make("SnakeThree", perturb={"mass": -1.0})
    with pytest.raises(ValueError, match="unknown perturbation"):
        envs.make("SnakeThree", perturb={"length": 2.0})


def _standing_height(model: mujoco.MjModel) -> float:
    d = mujoco.MjData(model)
    mujoco.mj_step(model, d, nstep=300)  # no action: the body settles on its feet
    return float(d.qpos[2])


def test_limb_length_is_the_generators_and_reaches_the_physics():
    def geom(m, name):
        return m.geom_size[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)]

    base = envs.make("CentipedeFour").mj_model
    long = envs.make("CentipedeFour", perturb={"limb": 1.3, "gear": 2.0}).mj_model
    short = envs.make("CentipedeFour", perturb={"limb": 0.8}).mj_model
    # capsule half-lengths (thigh 0.14, foot 0.3) scale; the hips stay on the torso
    for name in ("legGeom_0", "footGeom_3"):
        np.testing.assert_allclose(geom(long, name)[1], 1.3 * geom(base, name)[1])
    foot = mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_BODY, "frontFoot_0")
    np.testing.assert_allclose(long.body_pos[foot], 1.3 * base.body_pos[foot])
    np.testing.assert_allclose(long.body_pos[foot - 1], base.body_pos[foot - 1])
    assert short.body_mass.sum() < base.body_mass.sum() < long.body_mass.sum()
    np.testing.assert_allclose(long.actuator_gear[:, 0], 2 * base.actuator_gear[:, 0])
    # longer legs stand the torso higher
    assert _standing_height(short) < _standing_height(base) < _standing_height(long)
    snake = envs.make("SnakeThree", perturb={"limb": 0.8})
    np.testing.assert_allclose(np.asarray(snake.mjx_model.body_pos)[2:, 0], -0.8)
    for name, message in (("WalkerHopper", "alive band"), ("Hopper", "generates")):
        with pytest.raises(ValueError, match=message):
            envs.make(name, perturb={"limb": 1.1})
    with pytest.raises(ValueError, match="limb-length scale"):
        envs.make("SnakeThree", perturb={"limb": 9.0})


def test_cli_robustness_sweep_of_a_shipped_agent(root, capsys):
    ck = root / "checkpoints" / "nervenet" / "SnakeThree"
    assert main(["robustness", str(ck), "--episodes", "2", "--factors",
                 "mass=0.8;strength=2;limb=1.2", "--json"]) == 0
    out = capsys.readouterr()
    res = json.loads(out.out.strip().splitlines()[-1])
    assert res["env"] == "SnakeThree" and len(res["mass"]) == len(res["strength"]) == 1
    assert len(res["limb"]) == 1 and np.isfinite(res["limb_mean"])
    assert res["mass_mean"] == res["mass"][0] and np.isfinite(res["base_reward"])
    assert "[robustness] SnakeThree strength x2" in out.err
    assert main(["robustness", str(ck), "--factors", "mass=-1"]) == 2
    assert "positive" in capsys.readouterr().err
    assert main(["robustness", str(ck), "--factors", "colour=2"]) == 2
