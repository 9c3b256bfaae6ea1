"""Any MJCF that MuJoCo compiles becomes an agent graph: tendon, site and body transmissions,
sensors, included files, settotalmass, an agent that is not the first body."""

import mujoco
import numpy as np
import pytest

from nervenet_jax import graph


def _leg(name: str, x: float, y: float) -> str:
    return f"""
      <body name="{name}_hip" pos="{x} {y} 0">
        <joint name="{name}_yaw" axis="0 0 1" range="-30 30"/>
        <joint name="{name}_lift" axis="1 0 0" range="-30 30"/>
        <geom type="capsule" fromto="0 0 0 {x} {y} 0" size=".04"/>
        <site name="{name}_knee_anchor" pos="{x / 2} {y / 2} .05"/>
        <body name="{name}_shin" pos="{x} {y} 0">
          <joint name="{name}_knee" axis="0 1 0" range="-60 0"/>
          <geom type="capsule" fromto="0 0 0 0 0 -.3" size=".03"/>
          <site name="{name}_toe" pos="0 0 -.3"/>
        </body>
      </body>"""


LEGS = [("fl", .2, .2), ("fr", .2, -.2), ("bl", -.2, .2), ("br", -.2, -.2)]
QUADRUPED = f"""
<mujoco model="tendon quadruped">
  <worldbody>
    <geom name="floor" type="plane" size="5 5 .1"/>
    <body name="torso" pos="0 0 .5">
      <freejoint name="root"/>
      <geom type="box" size=".25 .25 .05"/>
      <site name="thruster"/>
      {''.join(_leg(*leg) for leg in LEGS)}
    </body>
  </worldbody>
  <tendon>
    {''.join(f'<fixed name="{n}_lift_t"><joint joint="{n}_lift" coef="1"/>'
             f'<joint joint="{n}_knee" coef="-0.5"/></fixed>' for n, _, _ in LEGS)}
    <spatial name="fl_extend"><site site="fl_knee_anchor"/><site site="fl_toe"/></spatial>
  </tendon>
  <actuator>
    {''.join(f'<motor name="{n}_yaw_m" joint="{n}_yaw"/>' for n, _, _ in LEGS)}
    {''.join(f'<motor name="lift_{n}" tendon="{n}_lift_t"/>' for n, _, _ in LEGS)}
    <motor name="extend_fl" tendon="fl_extend"/>
    <general name="push_fr" site="fr_toe" gear="0 0 1 0 0 0"/>
  </actuator>
</mujoco>"""


def test_tendon_site_and_body_actuators_land_on_joint_nodes():
    ag = graph.from_mjcf(QUADRUPED)
    m = mujoco.MjModel.from_xml_string(QUADRUPED)
    assert ag.action_size == m.nu == 10 and ag.node_types[0] == "root"
    driven = [ag.node_names[n] for n in ag.actuated_nodes]
    assert driven[:4] == ["fl_yaw", "fr_yaw", "bl_yaw", "br_yaw"]
    # a fixed tendon drives the joint it moves most (coefficient 1 against -0.5)
    assert driven[4:8] == ["fl_lift", "fr_lift", "bl_lift", "br_lift"]
    # a spatial tendon: the nearest joint above the deepest body it passes (the shin)
    assert driven[8] == "fl_knee"
    assert driven[9] == "fr_knee"  # a site transmission: its body's joint
    assert ag.action_size == len(set(zip(ag.actuated_nodes, ag.actuator_slots)))
    assert {ag.node_kinds[ag.node_names.index(n)] for n in ("fl_lift", "br_lift")} == \
        {"fl_lift", "br_lift"}  # the names carry no number: each its own kind


def test_includes_sensors_settotalmass_and_a_body_before_the_agent(tmp_path):
    (tmp_path / "arm.xml").write_text("""
<mujoco>
  <body name="upper" pos="0 0 1">
    <joint name="shoulder_1" axis="0 1 0"/>
    <geom type="capsule" fromto="0 0 0 .3 0 0" size=".04"/>
    <body name="lower" pos=".3 0 0">
      <joint name="elbow_1" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 .3 0 0" size=".03"/>
      <site name="tip" pos=".3 0 0"/>
    </body>
  </body>
</mujoco>""")
    (tmp_path / "main.xml").write_text("""
<mujoco model="included arm">
  <compiler settotalmass="7"/>
  <worldbody>
    <body name="table" pos="2 0 0"><geom type="box" size=".5 .5 .5"/></body>
    <include file="arm.xml"/>
  </worldbody>
  <actuator>
    <position joint="shoulder_1" kp="10"/><velocity joint="elbow_1" kv="1"/>
    <motor joint="elbow_1"/>
  </actuator>
  <sensor><jointpos joint="elbow_1"/><framepos objtype="site" objname="tip"/></sensor>
</mujoco>""")
    ag = graph.from_mjcf(tmp_path / "main.xml")
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "main.xml"))
    assert abs(m.body_mass.sum() - 7) < 1e-6
    assert "table" not in ag.node_names
    assert ag.node_names == ("upper", "shoulder_1", "elbow_1")
    assert [ag.node_names[n] for n in ag.actuated_nodes] == ["shoulder_1", "elbow_1", "elbow_1"]
    assert list(ag.actuator_slots) == [0, 0, 1]
    assert ag.node_kinds[1:] == ("shoulder", "elbow")


def test_an_actuator_that_moves_no_joint_is_one_clear_error():
    xml = """
<mujoco><worldbody><site name="fixed"/>
  <body name="b"><joint name="j"/><geom size=".1"/></body></worldbody>
  <actuator><motor joint="j"/><general site="fixed" gear="0 0 1 0 0 0"/></actuator></mujoco>"""
    with pytest.raises(ValueError, match="moves no joint") as err:
        graph.from_mjcf(xml)
    assert "\n" not in str(err.value)


@pytest.fixture(scope="module")
def quadruped(tmp_path_factory):
    path = tmp_path_factory.mktemp("body") / "quadruped.xml"
    path.write_text(QUADRUPED.replace('<motor name="extend_fl"', '<motor name="extend_fl" '
                                      'ctrllimited="true" ctrlrange="-30 30"'))
    return path


def test_the_generic_task_on_mjx_and_c_mujoco_agree(quadruped, quick_jit):
    """``envs.from_mjcf``: forward speed of the root, the healthy band ends the episode, the
    actions mapped onto control ranges; C MuJoCo (evaluation) gives the MJX env's reward."""
    import jax
    import jax.numpy as jnp

    from nervenet_jax import envs

    env = envs.from_mjcf(str(quadruped), task="healthy_z=0.2:1.0,healthy_reward=1",
                         profile="fast")
    assert env.obs_spec.qpos_skip == 2 and env.observation_size == env.graph.observation_size
    assert env.ctrl_of(np.ones(env.action_size))[8] == 30.0  # the ranged actuator
    state = quick_jit(env.reset)(jax.random.PRNGKey(0))
    action = jnp.linspace(-1, 1, env.action_size)
    nxt = quick_jit(env.step)(state, action)
    assert nxt.obs.shape == (env.observation_size,) and np.isfinite(float(nxt.reward))
    forward = float(nxt.metrics["forward_reward"])
    ctrl = 1e-3 * float(jnp.sum(action ** 2))
    assert abs(float(nxt.reward) - (forward + 1.0 - ctrl)) < 1e-4
    host = envs.host.HostEnv(env, 1, threads=1)
    try:
        host.reset(jax.random.PRNGKey(0)[None])
        res = host.step(np.asarray(action)[None])
    finally:
        host.close()
    assert abs(float(res.reward[0]) - float(nxt.reward)) < 0.05
    with pytest.raises(ValueError, match="unknown option"):
        envs.from_mjcf(str(quadruped), task="speed=2")


def test_cli_train_and_evaluate_an_xml_body(quadruped, tmp_path, capsys):
    import json

    from nervenet_jax import checkpoint
    from nervenet_jax.cli import main

    out = tmp_path / "run"
    assert main(["train", "--xml", str(quadruped), "--task", "healthy_z=0.2:1.0",
                 "--total-steps", "64", "--num-envs", "4", "--unroll-length", "8",
                 "--num-minibatches", "2", "--update-epochs", "1", "--reset-pool", "4",
                 "--max-episode-steps", "20", "--out", str(out), "--no-progress",
                 "--compile-cache", "none", "--profile", "fast",  # the cheaper compile
                 "--iterations-per-call", "0"]) == 0
    ck = checkpoint.load(out)
    assert ck.config.env.name == str(quadruped.resolve()) and len(ck.config.env.xml_sha256) == 64
    capsys.readouterr()
    moved = tmp_path / "moved.xml"
    moved.write_text(quadruped.read_text())
    assert main(["evaluate", str(out), "--xml", str(moved), "--episodes", "2",
                 "--max-steps", "5", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["episodes"] == 2 and np.isfinite(result["reward_mean"])
    changed = tmp_path / "changed.xml"
    changed.write_text(quadruped.read_text().replace('size=".04"', 'size=".05"', 1))
    assert main(["evaluate", str(out), "--xml", str(changed), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "not the file this run was trained on" in err and len(err.splitlines()) == 1
    # zero-shot onto another MJCF body of the same node kinds (thicker legs), and the source's
    # file located by --xml; a body of unknown kinds is one line, exit 2
    assert main(["transfer", "--from", str(out), "--xml", str(moved), "--to", str(changed),
                 "--episodes", "2", "--max-steps", "5"]) == 0
    table = json.loads(capsys.readouterr().out)
    assert [r["scheme"] for r in table["rows"]] == ["nervenet", "random"]
    assert table["rows"][0]["target"] == str(changed) and table["rows"][0]["episodes"] == 2
    assert main(["transfer", "--from", str(out), "--xml", str(moved), "--to", "SnakeThree",
                 "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "node kinds" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("argv,message", [
    (["train", "--xml", "/no/such/robot.xml"], "not found"),
    (["train", "--xml", "BODY", "--task", "speed=2"], "unknown option"),
    (["train", "--xml", "BODY", "--env", "SnakeThree"], "leave out --env"),
    (["train", "--env", "SnakeThree", "--task", "max_tilt=1"], "--xml body"),
])
def test_bad_xml_input_exits_2_with_one_line(argv, message, quadruped, capsys):
    from nervenet_jax.cli import main

    argv = [str(quadruped) if a == "BODY" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
