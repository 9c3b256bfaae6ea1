"""Networks (padding invariance, variants) and PPO pieces (GAE, normaliser, loss); each speed
setting against the reference network: tests/test_perf.py."""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nervenet_jax import assets, graph, models
from nervenet_jax.config import TrainConfig
from nervenet_jax.ppo import gae, init_stats, normalize, pool_stats, update_stats


class Spec(NamedTuple):
    """Network and speed settings of one graph network, by flag name (a test's shorthand)."""

    hidden: int = 64
    kind_embed: int = 32
    prop_steps: int = 4
    aggregation: str = "mean"
    update: str = "gru"
    output: str = "shared"
    value: str = "mlp"
    edge_direction: str = "undirected"
    edge_types: bool = True
    directed_kinds: tuple[str, ...] = ()
    message_passing: str = "segment"
    layout: str = "batch"
    typed_matmul: str = "gather"
    weight_grad: str = "dot"
    matmul_precision: str = "float32"
    prop_loop: str = "unroll"


def make(model: str, g: graph.PaddedGraph, spec: Spec = Spec()) -> models.Network:
    """``models.make_network`` of the settings ``spec`` (validated as the config does)."""
    cfg = TrainConfig.from_flat(model=model, **spec._asdict())
    cfg.network.validate()
    cfg.perf.validate()
    return models.make_network(model, g, cfg.network, cfg.perf)

SIX = graph.from_mjcf(assets.all_models()["CentipedeSix"])
SIX_STAR = graph.from_mjcf(assets.all_models()["CentipedeSix"], star=True)
OBS = jax.random.normal(jax.random.PRNGKey(1), (5, SIX.observation_size))


@pytest.mark.parametrize("model,spec", [
    ("nervenet", Spec()),
    ("nervenet", Spec(message_passing="dense", output="per_kind", value="gnn")),
    ("nervenet", Spec(aggregation="max", update="mlp", value="shared")),
    ("nervenet", Spec(aggregation="sum", prop_steps=2)),
    ("nervenet", Spec(edge_direction="directed", message_passing="dense")),
    ("nervenet", Spec(edge_direction="directed", message_passing="senders")),
    ("nervenet", Spec(edge_direction="tied", message_passing="senders")),
    ("treenet", Spec()),
    ("treenet", Spec(edge_direction="directed")),
    ("mlp", Spec()),
])
def test_padding_is_invisible(model, spec):
    ag = SIX_STAR if model == "treenet" else SIX
    net = make(model, graph.pad(ag), spec)
    params = net.init(jax.random.PRNGKey(0))
    mean, log_std, value = jax.jit(net.apply)(params, OBS)
    assert mean.shape == (5, 16) and log_std.shape == (5, 16) and value.shape == (5,)
    big = graph.pad(ag, num_nodes=30, num_edges=70, obs_per_node=20, num_actions=21,
                    observation_size=160)
    net2 = make(model, big, spec)
    params2 = models.pad_params(params, net2.init(jax.random.PRNGKey(5)))
    mean2, log_std2, value2 = net2.apply(params2, graph.pad_observation(OBS, 160))
    np.testing.assert_allclose(mean2[:, :16], mean, atol=1e-5)
    np.testing.assert_allclose(value2, value, atol=1e-5)
    np.testing.assert_allclose(log_std2[:, :16], log_std, atol=1e-6)
    assert float(jnp.abs(mean2[:, 16:]).max()) == 0.0


def test_nervenet_weights_drive_any_size():
    spec = Spec(prop_steps=2)
    net6 = make("nervenet", graph.pad(SIX), spec)
    params = net6.init(jax.random.PRNGKey(0))
    forty = graph.from_mjcf(assets.all_models()["CentipedeForty"])
    net40 = make("nervenet", graph.pad(forty, kinds=SIX.kinds), spec)
    moved = models.transfer_params("nervenet", params, net40.init(jax.random.PRNGKey(1)), SIX,
                                   forty)
    assert jax.tree_util.tree_map(jnp.shape, moved["gnn"]) == \
        jax.tree_util.tree_map(jnp.shape, params["gnn"])
    mean, _, _ = net40.apply(moved, jnp.zeros((2, forty.observation_size)))
    assert mean.shape == (2, 118) and bool(jnp.all(jnp.isfinite(mean)))


@pytest.mark.parametrize("message_passing", ["segment", "dense"])
def test_directed_edges_split_the_message_functions(message_passing):
    # with the up-the-tree functions equal to the down ones, directed is undirected; with other
    # up functions the actions change, so direction reaches the output
    spec = Spec(prop_steps=2, message_passing=message_passing)
    undirected = make("nervenet", graph.pad(SIX), spec)
    directed = make("nervenet", graph.pad(SIX),
                                   spec._replace(edge_direction="directed"))
    params = undirected.init(jax.random.PRNGKey(0))
    shapes = jax.tree_util.tree_map(jnp.shape, directed.init(jax.random.PRNGKey(0)))
    assert shapes["gnn"]["message"]["w"] == (2 * len(graph.EDGE_TYPES), 64, 64)
    tied = {**params, "gnn": {**params["gnn"], "message": jax.tree_util.tree_map(
        lambda w: jnp.concatenate([w, w]), params["gnn"]["message"])}}
    mean = undirected.apply(params, OBS)[0]
    np.testing.assert_allclose(directed.apply(tied, OBS)[0], mean, atol=1e-6)
    t = len(graph.EDGE_TYPES)
    flipped = {**tied, "gnn": {**tied["gnn"], "message": jax.tree_util.tree_map(
        lambda w: w.at[t:].multiply(-1.0), tied["gnn"]["message"])}}
    assert float(jnp.abs(directed.apply(flipped, OBS)[0] - mean).max()) > 1e-3


@pytest.mark.parametrize("direction", ["undirected", "directed"])
def test_without_edge_types_one_function_serves_every_edge_type(direction):
    # appendix A.4's "disable edge type": the one-function network is the typed network whose
    # functions per edge type are all equal, on every message path; other typed functions
    # change the actions, so the types reach the output
    spec = Spec(prop_steps=2, edge_direction=direction, edge_types=False)
    one = make("nervenet", graph.pad(SIX), spec)
    params = one.init(jax.random.PRNGKey(0))
    ways = 2 if direction == "directed" else 1
    assert params["gnn"]["message"]["w"].shape == (ways, 64, 64)
    outs = [make("nervenet", graph.pad(SIX), spec._replace(message_passing=m))
            .apply(params, OBS)[0] for m in ("segment", "dense", "senders")]
    for other in outs[1:]:
        np.testing.assert_allclose(other, outs[0], atol=1e-5)
    t = len(graph.EDGE_TYPES)
    typed = make("nervenet", graph.pad(SIX), spec._replace(edge_types=True))
    spread = {**params, "gnn": {**params["gnn"], "message": jax.tree_util.tree_map(
        lambda w: jnp.repeat(w, t, axis=0), params["gnn"]["message"])}}
    np.testing.assert_allclose(typed.apply(spread, OBS)[0], outs[0], atol=1e-5)
    varied = {**spread, "gnn": {**spread["gnn"], "message": jax.tree_util.tree_map(
        lambda w: w.at[1].multiply(-1.0), spread["gnn"]["message"])}}
    assert float(jnp.abs(typed.apply(varied, OBS)[0] - outs[0]).max()) > 1e-3


def test_directed_kinds_give_own_up_functions_to_those_kinds_alone():
    base = Spec(prop_steps=2, edge_direction="directed")
    undirected = make("nervenet", graph.pad(SIX),
                                     base._replace(edge_direction="undirected"))
    params = undirected.init(jax.random.PRNGKey(0))
    flipped = {**params, "gnn": {**params["gnn"], "message": jax.tree_util.tree_map(
        lambda w: jnp.concatenate([w, -w]), params["gnn"]["message"])}}
    mean = undirected.apply(params, OBS)[0]
    # the root sends nothing up the tree: its up functions are never read
    rooted = make("nervenet", graph.pad(SIX),
                                 base._replace(directed_kinds=("root",)))
    np.testing.assert_allclose(rooted.apply(flipped, OBS)[0], mean, atol=1e-6)
    spine = base._replace(directed_kinds=("body", "bodyupdown"))
    outs = [make("nervenet", graph.pad(SIX), spine._replace(message_passing=m))
            .apply(flipped, OBS)[0] for m in ("segment", "dense", "senders")]
    assert float(jnp.abs(outs[0] - mean).max()) > 1e-3  # the spine's up functions are read
    for other in outs[1:]:
        np.testing.assert_allclose(other, outs[0], atol=1e-5)
    full = make("nervenet", graph.pad(SIX), base).apply(flipped, OBS)[0]
    assert float(jnp.abs(full - outs[0]).max()) > 1e-3  # the legs' are not
    with pytest.raises(ValueError, match="needs --edge-direction"):
        make("nervenet", graph.pad(SIX), Spec(directed_kinds=("body",)))
    with pytest.raises(ValueError, match="not node kinds"):
        make("nervenet", graph.pad(SIX), base._replace(directed_kinds=("tail",)))


def test_tied_directions_start_undirected_and_learn_apart():
    """edge_direction='tied' is the undirected network at initialisation, the directed one
    whose functions are the shared weights plus the differences afterwards, and its gradient
    reaches both the shared weights and each direction's difference."""
    spec = Spec(prop_steps=2, message_passing="senders", layout="node")
    pg = graph.pad(SIX)
    undirected, directed, tied = (make("nervenet", pg,
                                                      spec._replace(edge_direction=d))
                                  for d in ("undirected", "directed", "tied"))
    key = jax.random.PRNGKey(0)
    params = tied.init(key)
    np.testing.assert_allclose(tied.apply(params, OBS)[0],
                               undirected.apply(undirected.init(key), OBS)[0], atol=1e-6)
    t = len(graph.EDGE_TYPES)
    delta = jax.tree_util.tree_map(lambda x: 0.1 * jax.random.normal(key, x.shape),
                                   params["gnn"]["message_delta"])
    moved = {**params, "gnn": {**params["gnn"], "message_delta": delta}}
    as_directed = {**moved, "gnn": {k: v for k, v in moved["gnn"].items()
                                    if k != "message_delta"}}
    as_directed["gnn"]["message"] = jax.tree_util.tree_map(
        lambda w, d: jnp.concatenate([w, w]) + d, params["gnn"]["message"], delta)
    mean = tied.apply(moved, OBS)[0]
    np.testing.assert_allclose(mean, directed.apply(as_directed, OBS)[0], atol=1e-5)
    assert float(jnp.abs(mean - tied.apply(params, OBS)[0]).max()) > 1e-3
    grad = jax.grad(lambda p: jnp.sum(tied.apply(p, OBS)[0] ** 2))(params)["gnn"]
    present = np.unique(pg.message_type(True)[np.asarray(pg.edge_mask)])
    for g in (grad["message"]["w"][present % t], grad["message_delta"]["w"][present]):
        assert bool(jnp.all(jnp.abs(g).sum(axis=(1, 2)) > 0))
    absent = np.setdiff1d(np.arange(2 * t), present)
    assert float(jnp.abs(grad["message_delta"]["w"][absent]).max()) == 0.0


def test_mlpaa_keeps_the_shared_part():
    eight = graph.from_mjcf(assets.all_models()["CentipedeEight"])
    net6 = make("mlp", graph.pad(SIX))
    net8 = make("mlp", graph.pad(eight))
    p6 = net6.init(jax.random.PRNGKey(0))
    p6 = jax.tree_util.tree_map(lambda x: x + 0.1, p6)  # non-zero biases and log-stds
    p8 = models.transfer_params("mlp", p6, net8.init(jax.random.PRNGKey(1)), SIX, eight,
                                "mlpaa")
    obs_map = models.transfer.observation_map(SIX, eight)
    act_map = models.transfer.action_map(SIX, eight)
    obs6 = np.array(OBS)
    unmapped = np.setdiff1d(np.arange(SIX.observation_size), obs_map)
    obs6[:, unmapped] = 0.0  # entries of no node: the world body's (always zero) cfrc_ext
    obs8 = np.zeros((5, eight.observation_size), np.float32)
    obs8[:, obs_map >= 0] = obs6[:, obs_map[obs_map >= 0]]
    m6, _, _ = net6.apply(p6, jnp.asarray(obs6))
    m8, _, _ = net8.apply(p8, jnp.asarray(obs8))
    np.testing.assert_allclose(np.asarray(m8)[:, act_map >= 0],
                               np.asarray(m6)[:, act_map[act_map >= 0]], atol=1e-5)
    pp = models.transfer_params("mlp", p6, net8.init(jax.random.PRNGKey(1)), SIX, eight,
                                "mlpp")
    np.testing.assert_array_equal(pp["policy"][1]["w"], p6["policy"][1]["w"])


def test_normaliser_of_new_nodes_pools_their_kind():
    from nervenet_jax.evaluate import transfer_obs_stats
    from nervenet_jax.ppo import RunningStats

    eight = graph.from_mjcf(assets.all_models()["CentipedeEight"])
    rng = np.random.default_rng(0)
    mean = (100 * rng.normal(size=SIX.observation_size)).astype(np.float32)  # |mean| >> std
    var = rng.uniform(0.5, 2.0, SIX.observation_size).astype(np.float32)
    out = transfer_obs_stats(RunningStats(jnp.asarray(mean), jnp.asarray(var), jnp.ones(())),
                             SIX, eight)
    out_mean, out_var = np.asarray(out.mean), np.asarray(out.var)
    six_nodes = {n: i for i, n in enumerate(SIX.node_names)}
    for j, name in enumerate(eight.node_names):
        obs = eight.node_obs[j]
        if name in six_nodes:  # the same part: its own statistics
            np.testing.assert_array_equal(out_mean[obs], mean[SIX.node_obs[six_nodes[name]]])
            continue
        same = [SIX.node_obs[i] for i, k in enumerate(SIX.node_kinds)
                if k == eight.node_kinds[j] and len(SIX.node_obs[i]) == len(obs)]
        assert same, f"{name} ({eight.node_kinds[j]}) has no counterpart in CentipedeSix"
        m = np.mean([mean[o] for o in same], axis=0)
        v = np.mean([var[o] + mean[o] ** 2 for o in same], axis=0) - m**2
        np.testing.assert_allclose(out_mean[obs], m, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(out_var[obs], v, rtol=1e-4, atol=1e-5)
    new = set(eight.node_names) - set(six_nodes)
    assert {"body_3", "bodyupdown_3", "lefthip_6", "ankle_7"} <= new
    same_body = transfer_obs_stats(RunningStats(jnp.asarray(mean), jnp.asarray(var),
                                                jnp.ones(())), SIX, SIX)
    covered = models.transfer.observation_map(SIX, SIX) >= 0
    np.testing.assert_array_equal(np.asarray(same_body.mean)[covered], mean[covered])
    np.testing.assert_array_equal(np.asarray(same_body.var)[covered], var[covered])


def test_split_weight_gradient_agrees_with_the_plain_one():
    """weight_grad='split' (chunked weight-gradient reduction) gives autodiff's gradients,
    for plain and per-node (node-major) weights, under vmap, and chunks that tile the rows."""
    from nervenet_jax.models.kernels import matmul_for, split_chunks

    assert split_chunks(100) == 1 and split_chunks(1024) == 4
    for rows, batch in ((557_056, 17), (131_072, 1), (1000, 3), (997, 1)):
        c = split_chunks(rows, batch)
        assert rows % c == 0 and 1 <= c <= max(1, 256 // batch)
    k = jax.random.split(jax.random.PRNGKey(3), 4)
    cases = [(jax.random.normal(k[0], (4, 256, 8)), jax.random.normal(k[1], (8, 5))),
             (jax.random.normal(k[2], (3, 2, 512, 8)), jax.random.normal(k[3], (3, 8, 5)))]
    for x, w in cases:
        def loss(x, w, wg):
            return jnp.sum(jnp.sin(matmul_for(wg)(x, w)))

        ref = jax.grad(loss, argnums=(0, 1))(x, w, "dot")
        got = jax.grad(loss, argnums=(0, 1))(x, w, "split")
        for a, b in zip(got, ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4)
        seeds = jax.vmap(jax.grad(loss, argnums=1), in_axes=(None, 0, None))
        ws = jnp.stack([w, 2 * w])
        np.testing.assert_allclose(seeds(x, ws, "split"), seeds(x, ws, "dot"), rtol=1e-4,
                                   atol=1e-4)
    with pytest.raises(ValueError, match="weight_grad"):
        matmul_for("splitk")


def test_matmul_precision_names():
    from nervenet_jax.models.kernels import precision_of

    assert precision_of("float32") == "highest"
    # a CPU computes every named precision in float32 (XLA:CPU rejects the bf16 splits)
    assert precision_of("bf16x3", "cpu") == "highest"
    assert precision_of("bf16x3", "gpu") == "BF16_BF16_F32_X3"
    with pytest.raises(ValueError, match="matmul precision"):
        precision_of("tf32")


def test_bad_model_settings():
    with pytest.raises(ValueError, match="unknown model"):
        make("transformer", graph.pad(SIX))
    with pytest.raises(ValueError, match="aggregation"):
        make("nervenet", graph.pad(SIX), Spec(aggregation="median"))
    with pytest.raises(ValueError, match="star graph"):
        make("treenet", graph.pad(SIX))
    with pytest.raises(ValueError, match="typed-matmul"):
        make("nervenet", graph.pad(SIX), Spec(typed_matmul="loop"))
    with pytest.raises(ValueError, match="matmul-precision"):
        make("nervenet", graph.pad(SIX), Spec(matmul_precision="tf32"))
    with pytest.raises(ValueError, match="hidden"):
        make("nervenet", graph.pad(SIX), Spec(hidden=16))


def test_gae_against_a_hand_computed_case():
    g, lam = 0.9, 0.5
    r = jnp.array([[1.0], [2.0], [3.0]])
    v = jnp.array([[0.5], [1.0], [1.5]])
    nv = jnp.array([[1.0], [7.0], [2.0]])  # step 1 ends by time limit: bootstrap on 7.0
    term = jnp.array([[0.0], [0.0], [1.0]])
    done = jnp.array([[0.0], [1.0], [1.0]])
    adv, ret = gae(r, v, nv, term, done, g, lam)
    d2 = 3.0 - 1.5  # terminated: no bootstrap
    d1 = 2.0 + g * 7.0 - 1.0
    d0 = 1.0 + g * 1.0 - 0.5
    expected = [d0 + g * lam * d1, d1, d2]
    np.testing.assert_allclose(np.asarray(adv)[:, 0], expected, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ret), np.asarray(adv) + np.asarray(v), rtol=1e-6)


def test_running_statistics_match_numpy():
    rng = np.random.default_rng(0)
    a, b = rng.normal(3, 2, (50, 4)), rng.normal(-1, 0.5, (70, 4))
    s = update_stats(update_stats(init_stats(4), jnp.asarray(a)), jnp.asarray(b))
    both = np.concatenate([a, b])
    np.testing.assert_allclose(s.mean, both.mean(0), rtol=1e-4)
    np.testing.assert_allclose(s.var, both.var(0), rtol=1e-4)
    x = normalize(s, jnp.asarray(both))
    assert float(jnp.abs(x).max()) <= 5.0


def test_statistics_pooled_by_kind_are_those_of_the_kind_as_one_stream():
    groups = graph.observation_groups(SIX)
    names = dict(zip(SIX.node_names, SIX.node_obs))
    hips = [names[n][0] for n in ("lefthip_0", "lefthip_2", "lefthip_4")]
    assert len({int(groups[i]) for i in hips}) == 1  # slot 0 of every left hip
    assert groups[names["lefthip_0"][0]] != groups[names["righthip_1"][0]]
    root = names["torso_0"]
    assert len(np.unique(groups[root])) == len(root)  # the one root: each entry alone
    rng = np.random.default_rng(0)
    size = SIX.observation_size
    a = rng.normal(rng.normal(size=size) * 3, rng.uniform(0.5, 2, size), (40, size))
    b = rng.normal(rng.normal(size=size), 1.0, (60, size))
    s = init_stats(size)
    for x in (a, b):  # pooled after every update, as training does
        s = pool_stats(update_stats(s, jnp.asarray(x)), groups)
    both = np.concatenate([a, b])
    for g in np.unique(groups):
        cols = both[:, groups == g].ravel()
        np.testing.assert_allclose(np.asarray(s.mean)[groups == g], cols.mean(), rtol=1e-4,
                                   atol=1e-5)
        np.testing.assert_allclose(np.asarray(s.var)[groups == g], cols.var(), rtol=1e-4)
    with pytest.raises(ValueError, match="groups has shape"):
        pool_stats(s, groups[:-1])


def test_runs_batched_by_map_equal_vmapped_runs():
    from nervenet_jax.train import over_runs, runs_batching

    def run(key, scale):  # a run with a loop inside, like a training run's scan
        x = jax.random.normal(key, (4, 3))
        out, _ = jax.lax.scan(lambda c, _: (c * scale + 1.0, None), x, None, length=3)
        return {"x": out, "sum": out.sum()}

    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    scales = jnp.array([0.5, 1.0, 2.0])
    mapped = jax.jit(over_runs(run, "map"))(keys, scales)
    vmapped = jax.jit(over_runs(run, "vmap"))(keys, scales)
    jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-6), mapped,
                           vmapped)
    assert mapped["x"].shape == (3, 4, 3)
    assert runs_batching("cpu") == "map" and runs_batching("gpu") == "vmap"
    with pytest.raises(ValueError, match="choose 'vmap' or 'map'"):
        over_runs(run, "pmap")


def test_mlp_bind_ties_the_weights_of_one_kind():
    """Swapping the observation slices of two left hips swaps their actions and nothing else
    (their weights are one kind's); the network's parameters do not depend on the body's
    size, so CentipedeFour's drive CentipedeEight."""
    from nervenet_jax import envs, graph, models

    g4 = envs.agent_graph("CentipedeFour")
    p4 = graph.pad(g4)
    net = models.make_network("mlp-bind", p4, TrainConfig().network)
    params = net.init(jax.random.PRNGKey(0))
    params = jax.tree_util.tree_map(  # larger output weights, so actions differ visibly
        lambda x: x * 50.0 if x.ndim == 3 and x.shape[-1] == p4.max_slots else x, params)
    rng = np.random.default_rng(0)
    obs = jnp.asarray(rng.normal(size=g4.observation_size), jnp.float32)
    hips = [i for i, n in enumerate(g4.node_names) if n.startswith("lefthip")]
    a, b = (np.asarray(g4.node_obs[i]) for i in hips[:2])
    swapped = obs.at[a].set(obs[b]).at[b].set(obs[a])
    mean, _, value = net.apply(params, obs)
    mean2, _, value2 = net.apply(params, swapped)
    act = [int(np.flatnonzero(np.asarray(g4.actuated_nodes) == i)[0]) for i in hips[:2]]
    assert abs(float(mean[act[0]] - mean[act[1]])) > 1e-4
    np.testing.assert_allclose(mean2[act[0]], mean[act[1]], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(mean2[act[1]], mean[act[0]], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(value2, value, rtol=1e-5, atol=1e-6)
    g8 = envs.agent_graph("CentipedeEight")
    net8 = models.make_network("mlp-bind", graph.pad(g8, kinds=p4.kinds), TrainConfig().network)
    shapes = jax.tree_util.tree_map(jnp.shape, params)
    assert jax.tree_util.tree_map(jnp.shape, net8.init(jax.random.PRNGKey(1))) == shapes
    mean8, _, _ = net8.apply(params, jnp.zeros(g8.observation_size))
    assert mean8.shape == (g8.action_size,) and bool(jnp.all(jnp.isfinite(mean8)))
