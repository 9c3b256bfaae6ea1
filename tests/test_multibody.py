"""One policy for several bodies: the union-graph network, the per-body loss, one training
program for two bodies of different families, and its checkpoint on each body and zero-shot."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nervenet_jax import checkpoint, envs, factory, models
from nervenet_jax import graph as graph_lib
from nervenet_jax.cli import main
from nervenet_jax.config import NetworkConfig, PerfConfig, TrainConfig
from nervenet_jax.ppo.losses import Batch, LossConfig, multi_ppo_loss, ppo_loss

BODIES = ("WalkerOstrich", "InvertedPendulum")  # two families: the union of their node kinds
TINY = TrainConfig.from_flat(env=",".join(BODIES), model="nervenet", total_steps=2 * 4 * 8,
                             num_envs=4, unroll_length=8, num_minibatches=2, update_epochs=2,
                             prop_steps=2, profile="fast", max_episode_steps=20, reset_pool=4,
                             obs_norm="kind")


def _graphs(model: str) -> list[graph_lib.AgentGraph]:
    return [envs.agent_graph(n, star=model == "treenet") for n in ("WalkerHopper", *BODIES)]


def _observations(graphs, size: int, key: int = 1) -> jax.Array:
    """Random observations of each body, zero past its own size (as the trainer pads them)."""
    obs = jax.random.normal(jax.random.PRNGKey(key), (len(graphs), 5, size))
    real = np.array([[j < g.observation_size for j in range(size)] for g in graphs])
    return obs * real[:, None, :]


def _alone(model, graphs, padded, b, net, perf):
    """Body ``b``'s own network (its graph padded only to the shared kinds) and its inputs."""
    own = graph_lib.pad(graphs[b], kinds=padded.kinds)
    return models.make_network(model, own, net, perf)


@pytest.mark.parametrize("model,value,perf", [
    ("nervenet", "mlp", None),
    ("nervenet", "shared", PerfConfig(layout="node", message_passing="dense")),
    ("nervenet", "gnn", PerfConfig(layout="batch", typed_matmul="select")),
    ("treenet", "mlp", PerfConfig()),
    ("mlp-sharing", "mlp", None),
    ("mlp-aggregation", "mlp", None),
])
def test_one_network_for_several_bodies_is_each_body_alone(model, value, perf):
    """The network of three bodies (union graph, one pass) gives each body what that body's
    own network gives with the same weights, cut to its sizes."""
    graphs = _graphs(model)
    padded = graph_lib.pad(graphs)
    net = NetworkConfig(model=model, value=value, prop_steps=2)
    multi = models.make_network(model, padded, net, perf)
    assert multi.bodies == 3
    params = multi.init(jax.random.PRNGKey(0))
    obs = _observations(graphs, padded.observation_size)
    mean, log_std, value_out = multi.apply(params, obs)
    assert mean.shape == (3, 5, padded.num_actions) and value_out.shape == (3, 5)
    for b, g in enumerate(graphs):
        alone = _alone(model, graphs, padded, b, net, perf)
        own = models.body_params(params, b) if model in models.MULTITASK_MLPS else params
        own = models.pad_params(own, alone.init(jax.random.PRNGKey(2)))
        m, s, v = alone.apply(own, obs[b, :, :g.observation_size])
        n = g.action_size
        np.testing.assert_allclose(m[:, :n], mean[b, :, :n], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(s[:, :n], log_std[b, :, :n], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(v, value_out[b], rtol=1e-4, atol=1e-4)
        assert float(jnp.abs(mean[b, :, n:]).max(initial=0.0)) == 0.0  # padded actions


def test_the_update_averages_the_bodies_gradients():
    """By hand: the gradient of the several-body loss is the mean of each body's PPO-loss
    gradient, each computed with that body's own network on its own steps."""
    graphs = _graphs("nervenet")
    padded = graph_lib.pad(graphs)
    net = NetworkConfig(prop_steps=2, value="shared")
    multi = models.make_network("nervenet", padded, net)
    params = multi.init(jax.random.PRNGKey(0))
    obs = _observations(graphs, padded.observation_size)
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    shape = obs.shape[:2] + (padded.num_actions,)
    act_mask = padded.act_mask.astype(jnp.float32)
    batch = Batch(obs, jax.random.normal(keys[0], shape) * act_mask[:, None],
                  jax.random.normal(keys[1], shape[:2]), jnp.zeros(shape), jnp.zeros(shape) - 0.5,
                  jax.random.normal(keys[2], shape[:2]), jax.random.normal(keys[3], shape[:2]))
    cfg, kl = LossConfig(), jnp.float32(0.1)
    grads = jax.grad(lambda p: multi_ppo_loss(multi.apply, p, batch, act_mask, kl, cfg)[0])(params)
    each = []
    for b, g in enumerate(graphs):
        alone = models.make_network("nervenet", graph_lib.pad(
            g, num_nodes=padded.num_nodes, num_edges=padded.senders.shape[-1],
            obs_per_node=padded.obs_index.shape[-1], num_actions=padded.num_actions,
            observation_size=padded.observation_size, kinds=padded.kinds), net)
        part = jax.tree_util.tree_map(lambda x, b=b: x[b], batch)
        each.append(jax.grad(lambda p, part=part, b=b, alone=alone: ppo_loss(
            alone.apply, p, part, act_mask[b], kl, cfg)[0])(params))
    mean_grad = jax.tree_util.tree_map(lambda *xs: sum(xs) / len(xs), *each)
    for a, e in zip(jax.tree_util.tree_leaves(grads), jax.tree_util.tree_leaves(mean_grad),
                    strict=True):
        np.testing.assert_allclose(a, e, rtol=1e-4, atol=1e-6)


def test_two_bodies_lower_as_one_program():
    """``jax.jit(train).lower(key)`` for two bodies of two families (mlp-aggregation)."""
    from nervenet_jax import make_train

    cfg = TINY.replace(model="mlp-aggregation", env="WalkerHopper,SnakeThree")
    lowered = jax.jit(make_train(cfg)).lower(jax.random.PRNGKey(0))
    params = lowered.out_info[0].params
    assert params["log_std"].shape == (2, 3)  # per body, padded to the larger action size


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("multi") / "run"
    argv = ["train", "--env", ",".join(BODIES), "--out", str(out), "--no-progress",
            "--compile-cache", "none", "--iterations-per-call", "0"]
    for key, value in TINY.flat().items():
        if key in ("env",) or value == TrainConfig().flat()[key]:
            continue
        argv += [f"--{key.replace('_', '-')}", str(value)]
    assert main(argv) == 0
    return out


def test_several_bodies_train_in_one_run(trained):
    rows = [json.loads(x) for x in (trained / "seed0" / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == TINY.num_iterations
    for name in BODIES:
        assert f"{name}/mean_reward" in rows[-1] and f"{name}/episode_return" in rows[-1]
    assert rows[-1]["env_steps"] == TINY.num_iterations * TINY.steps_per_iteration
    ck = checkpoint.load(trained)
    assert ck.config.env.names == BODIES
    assert ck.obs_stats.mean.shape == (2, factory.padded_graph(ck.config).observation_size)
    assert [g["name"] for g in ck.meta["graph"]] == list(BODIES)


def test_a_run_of_several_bodies_plots_a_curve_per_body(trained, tmp_path):
    from nervenet_jax.plotting import plot_runs, run_bodies

    assert run_bodies(trained) == list(BODIES)
    out = plot_runs([trained], tmp_path / "curves.png")
    assert out.stat().st_size > 0


def test_a_several_body_checkpoint_on_each_body_and_zero_shot(trained, capsys):
    capsys.readouterr()
    assert main(["evaluate", str(trained), "--episodes", "2", "--max-steps", "5", "--json"]) == 0
    both = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(both["bodies"]) == set(BODIES)
    assert all(r["episodes"] == 2 for r in both["bodies"].values())
    # WalkerKangaroo's kinds are all the Ostrich's: zero-shot
    assert main(["evaluate", str(trained), "--env", "WalkerKangaroo", "--episodes", "2",
                 "--max-steps", "5", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["env"] == "WalkerKangaroo" and np.isfinite(result["reward_mean"])


def test_a_body_of_the_set_evaluates_with_its_own_normaliser(trained):
    from nervenet_jax import evaluate

    ck = checkpoint.load(trained)
    policy = evaluate.policy_for(ck, BODIES[1], profile="fast", max_steps=5)
    size = factory.agent_graph(BODIES[1], "nervenet").observation_size
    np.testing.assert_allclose(policy.obs_stats.mean, ck.obs_stats.mean[1, :size])
    assert policy.network.bodies == 0  # the body's own network


@pytest.mark.parametrize("argv,message", [
    (["train", "--env", "WalkerHopper,Nope"], "unknown environment 'Nope'"),
    (["train", "--env", "WalkerHopper,WalkerHopper"], "names a body twice"),
    (["train", "--env", "WalkerHopper,SnakeThree", "--model", "mlp"], "mlp-sharing"),
])
def test_bad_body_lists_exit_2_with_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_a_body_of_unknown_kinds_is_refused(trained, capsys):
    assert main(["evaluate", str(trained), "--env", "CentipedeFour", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "not in the vocabulary" in err and len(err.splitlines()) == 1
