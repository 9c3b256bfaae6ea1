import mujoco
import numpy as np
import pytest

from nervenet_jax import assets

# Reference sizes of the original XMLs loaded in MuJoCo 4 (original-nervenet.md, section 1).
REFERENCE = {
    "CentipedeFour": (11, 11, 17, 16, 10, 15.2882),
    "CentipedeSix": (16, 17, 23, 22, 16, 22.9324),
    "CentipedeEight": (21, 23, 29, 28, 22, 30.5765),
    "CentipedeTwenty": (51, 59, 65, 64, 58, 76.4412),
    "CentipedeForty": (101, 119, 125, 124, 118, 152.8825),
    "CpCentipedeSix": (16, 17, 23, 22, 12, 22.9324),
}


def test_committed_models_match_the_generator(root):
    folder = root / "assets" / "mjcf"
    models = assets.all_models()
    on_disk = {p.stem for p in folder.glob("*.xml")}
    assert on_disk == set(models), "run `nervenet-jax assets` to regenerate assets/mjcf"
    for name, xml in models.items():
        assert (folder / f"{name}.xml").read_text() == xml, (
            f"{name}.xml is out of date: run `nervenet-jax assets`")


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_sizes_and_masses_match_the_original(name):
    m = mujoco.MjModel.from_xml_string(assets.all_models()[name])
    nbody, njnt, nq, nv, nu, mass = REFERENCE[name]
    assert (m.nbody, m.njnt, m.nq, m.nv, m.nu) == (nbody, njnt, nq, nv, nu)
    assert abs(float(m.body_mass.sum()) - mass) < 1e-3
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.timestep == pytest.approx(0.01)


def test_centipede_details():
    m = mujoco.MjModel.from_xml_string(assets.centipede_xml(6))
    jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
    assert m.jnt_range[jid("ankle_2")] == pytest.approx(
        [np.pi * 30 / 180, np.pi * 100 / 180])
    assert m.jnt_range[jid("bodyupdown_1")] == pytest.approx(
        [-np.pi * 10 / 180, np.pi * 30 / 180])
    gears = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a): m.actuator_gear[a, 0]
             for a in range(m.nu)}
    assert gears["lefthip_0"] == 150 and gears["ankle_5"] == 150 and gears["body_2"] == 100
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert m.geom_conaffinity[floor] == 1
    assert sum(m.geom_conaffinity) == 1  # bodies touch the floor, never each other
    assert m.dof_armature[0] == 0 and m.dof_armature[6] == 1


def test_crippled_centipede_drops_the_front_motors():
    m = mujoco.MjModel.from_xml_string(assets.centipede_xml(8, crippled=True))
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in range(m.nu)}
    assert not names & set(assets.CRIPPLED_JOINTS)
    assert m.njnt == 23  # the joints stay


def test_snake_details():
    m = mujoco.MjModel.from_xml_string(assets.snake_xml(5))
    assert (m.nq, m.nu) == (7, 4)
    assert m.opt.viscosity == pytest.approx(0.1) and m.opt.density == pytest.approx(4000)
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip") >= 0


def test_bad_sizes_raise():
    with pytest.raises(ValueError):
        assets.centipede_xml(5)
    with pytest.raises(ValueError):
        assets.snake_xml(1)
