"""Every ``PerfConfig`` setting changes speed, never results: each one held to the reference
path (``models/nervenet.py`` for the networks, the plain batch and fresh resets for the env)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nervenet_jax import envs, factory, graph, models
from nervenet_jax.config import PerfConfig, TrainConfig

# cheaper compiles for programs run once (as conftest's quick_jit)
QUICK_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}
REFERENCE = PerfConfig(layout="batch", message_passing="segment", typed_matmul="gather",
                       weight_grad="dot", matmul_precision="float32", prop_loop="unroll")
SETTINGS = [("layout", "node"), ("message_passing", "dense"), ("message_passing", "senders"),
            ("typed_matmul", "select"), ("typed_matmul", "stack"), ("typed_matmul", "group"),
            ("weight_grad", "split"), ("prop_loop", "scan"), ("matmul_precision", "bf16x3")]
NETWORKS = {  # a directed NerveNet-2 with per-kind outputs; a tied TreeNet-1, sums, MLP update
    "nervenet": dict(prop_steps=2, edge_direction="directed", value="gnn", output="per_kind"),
    "treenet": dict(prop_steps=2, edge_direction="tied", aggregation="sum", update="mlp",
                    value="shared"),
}


@pytest.fixture(scope="module")
def reference():
    """Per network: its config, graph, parameters (moved off their init) and the reference
    outputs and gradients on a batch of observations."""
    out = {}
    for name, settings in NETWORKS.items():
        model = name.split("-")[0]
        cfg = TrainConfig.from_flat(env="CentipedeFour", model=model, **settings)
        g = graph.pad(factory.agent_graph("CentipedeFour", model))
        net = models.make_network(model, g, cfg.network)  # perf None: models/nervenet.py
        params = jax.tree_util.tree_map(lambda x: x + 0.05, net.init(jax.random.PRNGKey(0)))
        obs = jax.random.normal(jax.random.PRNGKey(1), (3, 4, g.observation_size))
        out[name] = (cfg, g, params, obs, _apply(net, params, obs), _grads(net, params, obs))
    return out


def _grads(net: models.Network, params, obs):
    def loss(p):
        mean, log_std, value = net.apply(p, obs)
        return jnp.sum(jnp.tanh(mean)) + 1e-2 * jnp.sum(value ** 2) + jnp.sum(log_std)

    return jax.jit(jax.grad(loss), compiler_options=QUICK_COMPILE)(params)


def _apply(net: models.Network, params, obs):
    return jax.jit(net.apply, compiler_options=QUICK_COMPILE)(params, obs)


@pytest.mark.parametrize("name", list(NETWORKS))
@pytest.mark.parametrize("field,value", SETTINGS)
def test_each_network_speed_setting_meets_the_reference(reference, name, field, value):
    cfg, g, params, obs, ref_out, ref_grads = reference[name]
    perf = dataclasses.replace(REFERENCE, **{field: value})
    fast = models.make_network(cfg.network.model, g, cfg.network, perf)
    out_tol, grad_tol = _tolerances(perf)
    for a, b in zip(_apply(fast, params, obs), ref_out, strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, **out_tol)
    for a, b in zip(jax.tree_util.tree_leaves(_grads(fast, params, obs)),
                    jax.tree_util.tree_leaves(ref_grads), strict=True):
        np.testing.assert_allclose(a, b, **grad_tol)


def _tolerances(perf: PerfConfig) -> tuple[dict, dict]:
    """Float32 rounding; a bf16x3 split keeps about 16 mantissa bits (on a GPU: measured up to
    7e-4 relative on the outputs; a CPU computes float32 whatever the setting)."""
    if perf.matmul_precision != "float32" and jax.default_backend() != "cpu":
        return dict(rtol=5e-3, atol=5e-3), dict(rtol=5e-2, atol=5e-3)
    return dict(rtol=1e-4, atol=2e-5), dict(rtol=1e-3, atol=1e-4)


def test_the_default_perf_block_is_the_reference_network(reference):
    """The defaults together (node layout, ...) and the shipped CentipedeSix agents' settings
    (dense, node, bf16x3) also meet the reference."""
    cfg, g, params, obs, ref_out, _ = reference["nervenet"]
    shipped = PerfConfig(layout="node", message_passing="dense", matmul_precision="bf16x3")
    for perf in (PerfConfig(), shipped):
        out = _apply(models.make_network("nervenet", g, cfg.network, perf), params, obs)
        np.testing.assert_allclose(out[0], ref_out[0], **_tolerances(perf)[0])


@pytest.fixture(scope="module")
def snake():
    return envs.make("SnakeThree", profile="fast", max_steps=5)


def test_batch_modes_step_the_same_states(snake, quick_jit):
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (3, snake.action_size), minval=-1.0)
    outs = []
    for mode in ("vmap", "map"):
        b = envs.Batched(envs.AutoReset(snake), mode)
        outs.append(quick_jit(lambda k, a, b=b: b.step(b.reset(k), a))(keys, actions))
    for a, c in zip(jax.tree_util.tree_leaves(outs[0]), jax.tree_util.tree_leaves(outs[1]),
                    strict=True):
        np.testing.assert_allclose(a, c, rtol=1e-4, atol=1e-5)  # a GPU's vmap: 1.2e-5


def test_a_reset_pool_holds_fresh_initial_states(snake, quick_jit):
    """A pool changes which initial states episodes start from, not their distribution: every
    pooled start is the reset of some key, and batch entries draw different ones."""
    b = envs.Batched(envs.AutoReset(snake), "vmap")
    states, pool = quick_jit(lambda k: b.begin(k, 16, 4))(jax.random.PRNGKey(2))
    k_pool, _ = jax.random.split(jax.random.PRNGKey(2))
    fresh = quick_jit(jax.vmap(snake.reset))(jax.random.split(k_pool, 4))
    np.testing.assert_allclose(pool.data.qpos, fresh.data.qpos, atol=1e-6)
    starts = np.asarray(states.data.qpos)
    assert all(np.abs(np.asarray(pool.data.qpos) - q).sum(-1).min() < 1e-6 for q in starts)
    assert len({tuple(np.round(q, 5)) for q in starts}) > 1
