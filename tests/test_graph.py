import mujoco
import numpy as np
import pytest

from conftest import gymnasium_assets
from nervenet_jax import assets, graph

MODELS = assets.all_models()


def g(name, **kw):
    spec = graph.ObsSpec(2, cfrc_ext=not name.startswith("Snake"))
    return graph.from_mjcf(MODELS[name], spec, **kw)


@pytest.mark.parametrize("name,nodes,edges,obs", [
    ("CentipedeFour", 11, 10, 97), ("CentipedeSix", 17, 16, 139),
    ("CentipedeEight", 23, 22, 181), ("SnakeThree", 3, 2, 8)])
def test_standard_graph_sizes(name, nodes, edges, obs):
    ag = g(name)
    assert ag.num_nodes == nodes
    assert ag.num_edges == 2 * edges  # both directions
    assert ag.observation_size == obs
    assert ag.node_types[0] == "root" and set(ag.node_types[1:]) == {"joint"}


def test_centipede_four_edges_follow_the_paper():
    ag = g("CentipedeFour")
    named = {(ag.node_names[s], ag.node_names[r]) for s, r in ag.edges if s < r}
    assert ("torso_0", "lefthip_0") in named and ("torso_0", "righthip_1") in named
    assert ("torso_0", "body_1") in named and ("body_1", "bodyupdown_1") in named
    assert ("body_1", "lefthip_2") in named and ("lefthip_2", "ankle_2") in named
    # every directed edge appears with its reverse
    pairs = {tuple(e) for e in ag.edges.tolist()}
    assert all((r, s) in pairs for s, r in pairs)


@pytest.mark.parametrize("name,star", [("CentipedeFour", False), ("SnakeFive", False),
                                       ("CentipedeSix", True)])
def test_edge_direction_marks_child_to_parent(name, star):
    ag = g(name, star=star)
    down = ag.edges[~ag.edge_up]
    up = {tuple(e) for e in ag.edges[ag.edge_up].tolist()}
    assert {(r, s) for s, r in down.tolist()} == up  # each up edge reverses a down edge
    parent = dict((r, s) for s, r in down.tolist())
    root = ag.num_nodes - 1 if star else 0
    assert len(parent) == ag.num_nodes - 1 and root not in parent  # one parent per node
    for node in range(ag.num_nodes):  # following parents always reaches the root
        for _ in range(ag.num_nodes):
            node = parent.get(node, node)
        assert node == root
    padded = graph.pad(ag, num_edges=ag.num_edges + 4)
    types = padded.message_type(directed=True)[: ag.num_edges]
    assert np.array_equal(types, ag.edge_types + len(graph.EDGE_TYPES) * ag.edge_up)
    assert float(padded.adjacency(directed=True).sum()) == ag.num_edges


def test_directed_kinds_split_only_the_messages_their_nodes_send_up():
    ag = g("CentipedeSix")
    padded = graph.pad(ag, num_edges=ag.num_edges + 4)
    spine = ("body", "bodyupdown")
    up = padded.message_up(spine)[: ag.num_edges]
    sender_kind = np.array([ag.node_kinds[s] for s in ag.edges[:, 0]])
    assert np.array_equal(up, ag.edge_up & np.isin(sender_kind, spine))
    assert up.sum() == 4  # body_1 -> torso_0, body_2 -> body_1, bodyupdown_i -> body_i
    types = padded.message_type(spine)[: ag.num_edges]
    assert np.array_equal(types, ag.edge_types + len(graph.EDGE_TYPES) * up)
    assert float(padded.adjacency(spine).sum()) == ag.num_edges
    assert not padded.message_up(("root",)).any()  # the root sends nothing up the tree
    assert np.array_equal(padded.message_up(True), padded.message_up(tuple(ag.kinds)))
    batched = graph.pad([ag, g("CentipedeEight")])
    assert batched.message_up(spine).sum(axis=1).tolist() == [4, 6]
    with pytest.raises(ValueError, match="not node kinds"):
        padded.message_up(("spine",))


def test_node_observations():
    ag = g("CentipedeFour")
    m = mujoco.MjModel.from_xml_string(MODELS["CentipedeFour"])
    nq = m.nq - 2
    root = ag.node_obs[0]
    assert len(root) == 17  # qpos[2:7] + qvel[0:6] + cfrc of torso_0
    assert list(root[:5]) == [0, 1, 2, 3, 4] and list(root[5:11]) == list(range(nq, nq + 6))
    i = ag.node_names.index("ankle_2")
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "ankle_2")
    b = m.jnt_bodyid[j]
    expected = [m.jnt_qposadr[j] - 2, nq + m.jnt_dofadr[j]] + \
        list(range(nq + m.nv + 6 * b, nq + m.nv + 6 * b + 6))
    assert list(ag.node_obs[i]) == expected
    covered = np.unique(np.concatenate(ag.node_obs))
    assert set(range(nq + m.nv)) <= set(covered.tolist())


def test_kinds_are_shared_across_sizes():
    four, forty, cp = g("CentipedeFour"), g("CentipedeForty"), g("CpCentipedeTen")
    assert four.kinds == forty.kinds == cp.kinds
    assert set(four.kinds) == {"root", "lefthip", "righthip", "ankle", "body", "bodyupdown"}
    assert four.kind_ids[four.node_names.index("ankle_0")] == \
        forty.kind_ids[forty.node_names.index("ankle_37")]
    assert g("SnakeThree").kinds == g("SnakeTen").kinds == ("root", "rot")


def test_actuated_nodes_follow_actuator_order():
    for name in ("CentipedeSix", "CpCentipedeSix", "SnakeFive"):
        ag = g(name)
        m = mujoco.MjModel.from_xml_string(MODELS[name])
        for a in range(m.nu):
            joint = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator_trnid[a, 0])
            assert ag.node_names[ag.actuated_nodes[a]] == joint
    cp = g("CpCentipedeSix")
    assert cp.num_nodes == 17 and cp.action_size == 12
    assert cp.node_names.index("ankle_0") not in cp.actuated_nodes  # passive, still a node
    # actuator order differs from joint order for the centipede
    six = g("CentipedeSix")
    assert list(six.actuated_nodes) != sorted(six.actuated_nodes)


def test_snake_root_merges_the_sliders_and_free_rotation():
    ag = g("SnakeThree")
    assert ag.node_joints[0] == ("slider1", "slider2", "rot_1")
    assert list(ag.node_obs[0]) == [0, 3, 4, 5]  # qpos[2] (rot_1), qvel[0:3]


def test_star_graph_for_treenet():
    ag = g("CentipedeSix", star=True)
    assert ag.num_nodes == 18 and ag.node_kinds[-1] == graph.SUPER_KIND
    assert ag.num_edges == 2 * 17
    assert all(graph.SUPER_KIND in (ag.node_kinds[s], ag.node_kinds[r]) for s, r in ag.edges)


GENERIC = """
<mujoco>
  <worldbody>
    <body name="base" pos="0 0 1">
      <freejoint name="free"/>
      <geom type="box" size=".2 .2 .1"/>
      <body name="shoulder" pos=".3 0 0">
        <joint name="ball" type="ball"/>
        <geom type="capsule" size=".05" fromto="0 0 0 .3 0 0"/>
        <body name="bracket" pos=".3 0 0">
          <geom type="sphere" size=".05"/>
          <body name="wrist">
            <joint name="wrist_x" axis="1 0 0"/>
            <joint name="wrist_y" axis="0 1 0"/>
            <joint name="slide" type="slide" axis="1 0 0"/>
            <geom type="sphere" size=".04"/>
          </body>
        </body>
      </body>
    </body>
    <body name="scenery"><geom type="box" size="1 1 .01" pos="3 3 0"/></body>
  </worldbody>
  <actuator>
    <motor joint="wrist_y"/><motor joint="ball" gear="1 0 0 0 0 0"/>
    <position joint="slide"/><motor joint="wrist_x"/><motor joint="slide"/>
  </actuator>
</mujoco>
"""


def test_generic_tree_with_ball_slide_several_joints_and_jointless_bodies():
    ag = graph.from_mjcf(GENERIC)
    assert ag.node_names == ("base", "ball", "bracket", "wrist_x", "wrist_y", "slide")
    assert ag.node_types == ("root", "joint", "body", "joint", "joint", "joint")
    assert "scenery" not in ag.node_names
    assert ag.node_joints[0] == ("free",)
    assert len(ag.node_obs[0]) == 5 + 6 + 6  # free qpos[2:7], qvel, cfrc
    assert len(ag.node_obs[1]) == 4 + 3 + 6  # ball quaternion, angular velocity, cfrc
    assert ag.node_obs[2].size == 6  # a body node sees its cfrc
    assert [ag.node_names[n] for n in ag.actuated_nodes] == [
        "wrist_y", "ball", "slide", "wrist_x", "slide"]
    assert list(ag.actuator_slots) == [0, 0, 0, 0, 1]  # two actuators on one joint
    edges = {(ag.node_names[s], ag.node_names[r]) for s, r in ag.edges if s < r}
    assert edges == {("base", "ball"), ("ball", "bracket"), ("bracket", "wrist_x"),
                     ("wrist_x", "wrist_y"), ("wrist_y", "slide")}
    padded = graph.pad(ag)
    assert padded.max_slots == 2


def test_accepts_path_string_and_model(tmp_path):
    path = tmp_path / "m.xml"
    path.write_text(GENERIC)
    m = mujoco.MjModel.from_xml_string(GENERIC)
    a, b, c = graph.from_mjcf(str(path)), graph.from_mjcf(path), graph.from_mjcf(m)
    assert a.node_names == b.node_names == c.node_names


@pytest.mark.skipif(gymnasium_assets() is None, reason="gymnasium (test extra) not installed")
@pytest.mark.parametrize("file,nodes", [
    ("ant.xml", 13), ("half_cheetah.xml", 7), ("hopper.xml", 4), ("walker2d.xml", 7),
    ("humanoid.xml", 20), ("swimmer.xml", 3), ("reacher.xml", 6), ("pusher.xml", 15),
    ("inverted_double_pendulum.xml", 4)])
def test_gymnasium_models(file, nodes):
    ag = graph.from_mjcf(gymnasium_assets() / file)
    m = mujoco.MjModel.from_xml_path(str(gymnasium_assets() / file))
    assert ag.num_nodes == nodes
    assert ag.action_size == m.nu and len(ag.actuated_nodes) == m.nu
    assert ag.num_edges == 2 * (ag.num_nodes - 1)  # a tree
    assert ag.node_types[0] == "root"


@pytest.mark.parametrize("source,message", [
    ("/no/such/model.xml", "not found"),
    ("<mujoco><worldbody><body></mujoco>", "malformed"),
    ("<mujoco><worldbody><body><joint/><geom size='1'/></body></worldbody></mujoco>",
     "no actuators"),
])
def test_bad_input(source, message):
    with pytest.raises(ValueError, match=message):
        graph.from_mjcf(source)


def test_pad_common_sizes_and_masks():
    a, b = g("CentipedeFour"), g("CentipedeSix")
    p = graph.pad([a, b])
    assert p.node_mask.shape == (2, 17) and int(p.node_mask[0].sum()) == 11
    assert p.edge_mask.shape == (2, 32) and int(p.edge_mask[0].sum()) == 20
    assert p.obs_index.shape == (2, 17, 17)
    assert p.act_mask.shape == (2, 16) and int(p.act_mask[0].sum()) == 10
    assert p.observation_size == 139
    adj = p.index(0).adjacency()
    assert float(adj.sum()) == 20.0
    one = p.index(1)
    assert np.array_equal(np.asarray(one.senders), b.edges[:, 0])
    with pytest.raises(ValueError, match="not in the vocabulary"):
        graph.pad(g("SnakeThree"), kinds=a.kinds)
    with pytest.raises(ValueError, match="cannot pad"):
        graph.pad(b, num_nodes=5)
