"""The one-program trainer, seeds under vmap, checkpoints and the CLI (tiny CPU configs)."""

import argparse
import json
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nervenet_jax import TrainConfig, checkpoint, make_train
from nervenet_jax.cli import add_config_flags, config_from_args, main
from nervenet_jax.train import Hyper

TINY = TrainConfig.from_flat(env="SnakeThree", model="nervenet", total_steps=3 * 8 * 16, num_envs=8,
                   unroll_length=16, num_minibatches=2, update_epochs=2, prop_steps=2,
                   profile="fast", max_episode_steps=20)
# The programs that do not test resets restart episodes from a pool of start states: without
# the reset's sampling and forward pass in the step, the program compiles faster on CPU.
POOLED = TINY.replace(reset_pool=4)


@pytest.fixture(scope="module")
def vmapped(quick_jit):
    rows, snapshots = [], []
    # the first iteration fits the value function alone (value_warmup), the other two all
    cfg = POOLED.replace(checkpoint_every=2, value_warmup=1)
    train = make_train(cfg, lambda run, it, m: rows.append((run, it, m)),
                       on_params=lambda run, it, p, s, o: snapshots.append((run, it, p, s)))
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    base = Hyper.from_config(TINY)
    hyper = Hyper(*(jnp.full((3,), x) for x in base[:-1]), run=jnp.arange(3))
    state, metrics = quick_jit(jax.vmap(train))(keys, hyper)
    jax.block_until_ready(state.params)
    return state, metrics, rows, snapshots


def test_calls_of_a_few_iterations_train_as_the_one_program(vmapped, quick_jit):
    """make_chunked: 3 iterations as calls of 2 (the last runs one and skips one) end where
    the one program of the vmapped fixture ends, metrics and all."""
    from nervenet_jax.train import make_chunked

    state, metrics, _, _ = vmapped
    cfg = POOLED.replace(checkpoint_every=2, value_warmup=1)
    chunked = make_chunked(cfg, 2)
    assert list(chunked.firsts()) == [0, 2]
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    hyper = Hyper.per_run(cfg, 3)
    ts, pool = quick_jit(jax.vmap(chunked.start))(keys, hyper)
    run = quick_jit(lambda t, h, p, first: jax.vmap(
        lambda a, b, c: chunked.run(a, b, c, first))(t, h, p))
    calls = []
    for first in chunked.firsts():
        ts, m = run(ts, hyper, pool, jnp.int32(first))
        calls.append(m)
    assert int(ts.iteration[0]) == 3 and calls[-1]["loss"].shape == (3, 2)
    for a, b in zip(jax.tree_util.tree_leaves(state.params), jax.tree_util.tree_leaves(ts.params),
                    strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)
    for key in ("loss", "kl", "episode_return", "env_steps"):
        joined = np.concatenate([np.asarray(m[key]) for m in calls], axis=1)[:, :3]
        np.testing.assert_allclose(joined, np.asarray(metrics[key]), rtol=1e-3, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(calls[-1]["loss"])[:, 1], 0.0)  # the skipped one
    with pytest.raises(ValueError, match="positive"):
        make_chunked(cfg, 0)


def test_periodic_snapshots_per_seed(vmapped):
    state, _, _, snapshots = vmapped
    # 3 iterations, every 2nd: one snapshot per seed, after iteration 2, not the final params
    assert sorted((run, it) for run, it, _, _ in snapshots) == [(0, 2), (1, 2), (2, 2)]
    final = jax.tree_util.tree_leaves(state.params)[0]
    for run, _, params, _ in snapshots:
        leaf = jax.tree_util.tree_leaves(params)[0]
        assert leaf.shape == final.shape[1:]
        assert not np.allclose(leaf, final[run])


def test_metrics_reach_the_host_per_seed(vmapped):
    _, metrics, rows, _ = vmapped
    assert sorted((r, i) for r, i, _ in rows) == [(r, i) for r in range(3) for i in (1, 2, 3)]
    m = rows[-1][2]
    for key in ("env_steps", "episode_return", "episode_length", "loss", "kl",
                "learning_rate", "policy_loss", "value_loss", "entropy"):
        assert key in m
    assert metrics["loss"].shape == (3, 3)
    assert np.all(np.isfinite(np.asarray(metrics["loss"])))
    assert float(metrics["env_steps"][0, -1]) == TINY.num_iterations * TINY.steps_per_iteration
    assert float(metrics["episodes"][0].sum()) > 0  # 20-step episodes end inside the run


def test_value_warmup_holds_the_policy_and_its_schedules(vmapped):
    _, metrics, _, _ = vmapped
    kl, clip = np.asarray(metrics["kl"]), np.asarray(metrics["clip_fraction"])
    assert np.all(kl[:, 0] < 1e-6) and np.all(clip[:, 0] == 0)  # iteration 1: policy held
    assert np.all(kl[:, 1:] > 1e-6)  # then it moves
    # held KL coefficient and adaptive learning rate: nothing moved to adapt to
    np.testing.assert_allclose(np.asarray(metrics["kl_coef"])[:, 0], TINY.ppo.kl_coef)
    np.testing.assert_allclose(np.asarray(metrics["learning_rate"])[:, :2], TINY.ppo.learning_rate)


def test_hold_policy_zeroes_all_but_the_value_function():
    from nervenet_jax.ppo.update import hold_policy

    tree = {"gnn": {"w": jnp.ones(3)}, "log_std": jnp.ones(2), "value": {"w": jnp.ones(4)}}
    held = hold_policy(tree, jnp.bool_(True))
    assert float(held["gnn"]["w"].sum()) == 0 and float(held["log_std"].sum()) == 0
    np.testing.assert_array_equal(held["value"]["w"], 1.0)
    free = hold_policy(tree, jnp.bool_(False))
    assert all(float(x.sum()) > 0 for x in jax.tree_util.tree_leaves(free))


def test_direction_decay_shrinks_only_the_tied_differences_after_each_step():
    """One PPO step with direction_decay D leaves every tied difference (1 - lr * D) times
    where it lands without decay, every other parameter where it lands; held in a warm-up."""
    from nervenet_jax.factory import make_setup
    from nervenet_jax.factory import optimizer as make_optimizer
    from nervenet_jax.ppo.losses import Batch
    from nervenet_jax.ppo.update import make_sgd
    from nervenet_jax.train import TrainState

    cfg = TINY.replace(edge_direction="tied", num_envs=4, unroll_length=4,
                              num_minibatches=1, update_epochs=1)
    setup = make_setup(cfg)
    key = jax.random.PRNGKey(3)
    params = setup.network.init(key)
    params["gnn"]["message_delta"] = jax.tree_util.tree_map(  # a difference to shrink
        lambda x: 0.1 * jax.random.normal(key, x.shape), params["gnn"]["message_delta"])
    n, obs, act = (cfg.steps_per_iteration, setup.padded.observation_size,
                   setup.padded.act_mask.shape[-1])
    k_obs, k_act, k_adv = jax.random.split(key, 3)
    batch = Batch(jax.random.normal(k_obs, (n, obs)), jax.random.normal(k_act, (n, act)),
                  jnp.zeros(n), jnp.zeros((n, act)), jnp.zeros((n, act)),
                  jax.random.normal(k_adv, (n,)), jnp.zeros(n))
    lr = 0.05
    results = {}
    for decay, warmup in ((0.0, 0), (4.0, 0), (4.0, 1)):
        c = cfg.replace(direction_decay=decay, value_warmup=warmup)
        optimizer = make_optimizer(c)
        ts = TrainState(params, optimizer.init(params), None, None, key, jnp.float32(0.1),
                        jnp.float32(lr), jnp.int32(0))
        sgd = make_sgd(c, setup.network, setup.padded.act_mask.astype(jnp.float32), optimizer)
        results[decay, warmup] = jax.jit(sgd)(ts, batch, Hyper.from_config(c))[0].params
    free, decayed, held = results[0.0, 0], results[4.0, 0], results[4.0, 1]
    for a, b in zip(jax.tree_util.tree_leaves(free["gnn"]["message_delta"]),
                    jax.tree_util.tree_leaves(decayed["gnn"]["message_delta"])):
        assert float(jnp.abs(a).max()) > 0
        np.testing.assert_allclose(b, (1.0 - lr * 4.0) * a, rtol=1e-5, atol=1e-7)
    rest = {**free, "gnn": {k: v for k, v in free["gnn"].items() if k != "message_delta"}}
    rest_d = {**decayed, "gnn": {k: v for k, v in decayed["gnn"].items()
                                 if k != "message_delta"}}
    for a, b in zip(jax.tree_util.tree_leaves(rest), jax.tree_util.tree_leaves(rest_d)):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(jax.tree_util.tree_leaves(params["gnn"]["message_delta"]),
                    jax.tree_util.tree_leaves(held["gnn"]["message_delta"])):
        np.testing.assert_array_equal(a, b)  # the policy, differences included, is held


def test_same_seed_same_result_other_seed_differs(vmapped):
    state, _, _, _ = vmapped
    leaves = jax.tree_util.tree_leaves(state.params)
    assert all(np.array_equal(x[0], x[1]) for x in leaves)
    assert any(not np.allclose(x[0], x[2]) for x in leaves)


def test_learning_rate_sweep_by_vmap(quick_jit):
    cfg = POOLED.replace(model="mlp", lr_schedule="constant", total_steps=128)
    train = make_train(cfg)
    base = Hyper.from_config(cfg)
    lrs = jnp.array([0.0, 1e-3])
    hyper = Hyper(lrs, *(jnp.full((2,), x) for x in base[1:-1]), run=jnp.arange(2))
    keys = jnp.stack([jax.random.PRNGKey(0)] * 2)
    state, metrics = quick_jit(jax.vmap(train))(keys, hyper)
    w = state.params["policy"][0]["w"]
    assert not np.allclose(w[0], w[1])
    np.testing.assert_allclose(np.asarray(metrics["learning_rate"][:, 0]), [0.0, 1e-3])


def test_treenet_trains_with_a_reset_pool_and_kind_pooled_statistics(quick_jit):
    from nervenet_jax.factory import make_setup
    from nervenet_jax.graph import observation_groups

    # 20-step episodes in 48 steps per env: each env restarts twice, from the pool of 4 starts
    cfg = POOLED.replace(model="treenet", total_steps=3 * 8 * 16, obs_norm="kind")
    state, metrics = quick_jit(make_train(cfg))(jax.random.PRNGKey(0))
    assert np.all(np.isfinite(np.asarray(metrics["loss"])))
    assert float(np.asarray(metrics["episodes"]).sum()) == 2 * cfg.run.num_envs
    setup = make_setup(cfg)
    groups = observation_groups(setup.graph, setup.padded.observation_size)
    mean, var = np.asarray(state.obs_stats.mean), np.asarray(state.obs_stats.var)
    shared = [g for g in np.unique(groups) if (groups == g).sum() > 1]
    assert shared, "SnakeThree's pods share no kind"
    for g in shared:  # one mean and variance per kind and slot, and a moving one
        np.testing.assert_allclose(mean[groups == g], mean[groups == g][0], rtol=1e-6)
        np.testing.assert_allclose(var[groups == g], var[groups == g][0], rtol=1e-6)
    assert np.ptp(var[[g for g in groups if g in shared]]) > 0


def test_short_run_improves_the_return():
    """The pendulum balances longer: the return of the last third of the iterations is twice
    the first iteration's (which acts with the initial policy) and above the first third's."""
    cfg = TrainConfig.from_flat(env="InvertedPendulum", model="mlp", total_steps=24_576,
                                num_envs=16, unroll_length=64, num_minibatches=4,
                                update_epochs=4)
    _, metrics = jax.jit(make_train(cfg))(jax.random.PRNGKey(0))
    r = np.asarray(metrics["episode_return"])  # mean return of the episodes each one finished
    third = len(r) // 3
    assert r[-third:].mean() > 2 * r[0], r
    assert r[-third:].mean() > r[:third].mean(), r


def test_invalid_configs_are_rejected_before_compiling():
    for bad, msg in [(dict(total_steps=0), "--total-steps"), (dict(num_envs=-1), "--num-envs"),
                     (dict(num_envs=0), "--num-envs"), (dict(unroll_length=0), "--unroll-length"),
                     (dict(num_minibatches=3), "--num-minibatches.*divisible"),
                     (dict(num_envs=3, num_minibatches=4, unroll_length=1), "divisible"),
                     (dict(model="gpt"), "--model"), (dict(env="Ant3"), "--env"),
                     (dict(model="random"), "random"), (dict(gamma=0.0), "--gamma"),
                     (dict(gamma=1.5), "--gamma"), (dict(learning_rate=float("nan")), "--learn"),
                     (dict(lr_schedule="cosine"), "--lr-schedule"),
                     (dict(reset_pool=-1), "--reset-pool"), (dict(obs_norm="node"), "--obs-norm"),
                     (dict(value_warmup=3), "--value-warmup"),
                     (dict(value_warmup=-1), "--value-warmup"),
                     (dict(matmul_precision="tf32"), "--matmul-precision"),
                     (dict(rk4_loop="unroll"), "--rk4-loop"),
                     (dict(model="mlp", typed_matmul="loop"), "--typed-matmul"),
                     (dict(direction_decay=1.0), "--edge-direction"),
                     (dict(edge_direction="tied", direction_decay=-1.0), "--direction-decay"),
                     (dict(directed_kinds=("rot",)), "needs --edge-direction"),
                     (dict(seeds=(1, 1)), "--seeds"),
                     (dict(edge_direction="directed", directed_kinds=("body",)), "not node kinds")]:
        with pytest.raises(ValueError, match=msg):
            make_train(TINY.replace(**bad))
    spine = TINY.replace(edge_direction="directed", directed_kinds=("rot",))
    assert TrainConfig.from_dict(json.loads(json.dumps(spine.to_dict()))) == spine
    for n in (4, 5, 7):  # defaults are valid for any num_envs >= 4
        TrainConfig.from_flat(env="SnakeThree", model="nervenet", total_steps=1000,
                              num_envs=n).validate()


def test_config_flags_parse_kind_lists():
    parser = argparse.ArgumentParser()
    add_config_flags(parser)
    args = parser.parse_args(["--edge-direction", "directed",
                              "--directed-kinds", "body, bodyupdown"])
    cfg = config_from_args(args, "cpu", TINY.replace(env="CentipedeFour"))
    assert cfg.network.directed_kinds == ("body", "bodyupdown")
    assert cfg.network.edge_direction == "directed"


def test_checkpoint_round_trip(vmapped, tmp_path):
    state, _, _, _ = vmapped
    params = jax.tree_util.tree_map(lambda x: x[2], state.params)
    stats = jax.tree_util.tree_map(lambda x: x[2], state.obs_stats)
    checkpoint.save(tmp_path / "ck", TINY, params, stats, graph={"name": "SnakeThree"})
    assert not list((tmp_path / "ck").glob(".checkpoint-*"))  # no temporary left behind
    ck = checkpoint.load(tmp_path / "ck")
    assert ck.config == TINY and ck.meta["graph"]["name"] == "SnakeThree"
    for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(ck.params)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(stats.mean, ck.obs_stats.mean)
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "checkpoint.npz").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable"):
        checkpoint.load(tmp_path / "bad")


def test_evaluation_backends_agree(vmapped):
    from nervenet_jax import evaluate

    state, _, _, _ = vmapped
    params = jax.tree_util.tree_map(lambda x: x[2], state.params)
    stats = jax.tree_util.tree_map(lambda x: x[2], state.obs_stats)
    ck = checkpoint.Checkpoint(TINY, params, stats, {})
    # ``fast`` (Euler) on both backends: the faithful physics' parity is test_envs' part
    policy = evaluate.policy_for(ck, "SnakeFour", profile="fast", max_steps=10)
    on_c = evaluate.rollout_mujoco(policy, 3, deterministic=True, seed=5)
    run = evaluate.make_rollout(policy, 3, deterministic=True)
    on_mjx = run(jax.random.PRNGKey(5), policy.params, policy.obs_stats)
    # the same start states and policy: C MuJoCo and MJX returns agree to float32 physics
    np.testing.assert_allclose(on_c[0], np.asarray(on_mjx[0]), atol=0.05)
    np.testing.assert_array_equal(on_c[1], np.asarray(on_mjx[1]))
    with pytest.raises(ValueError, match="backend"):
        evaluate.evaluate(policy, 2, backend="gpu-please")
    # auto is C MuJoCo on every machine (MJX's per-target compile only pays for huge batches)
    assert [evaluate.resolve_backend(b) for b in ("auto", "mujoco", "mjx")] == \
        ["mujoco", "mujoco", "mjx"]


@pytest.fixture
def compile_cache(tmp_path):
    """A persistent compilation cache in ``tmp_path`` for one test, and its hits; then none."""
    from jax.experimental.compilation_cache import compilation_cache

    hits = []

    def listen(event: str, **kwargs) -> None:
        if event == "/jax/compilation_cache/cache_hits":
            hits.append(event)

    min_time = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    # JAX opens its cache once per process: an earlier test's train fixed the folder
    compilation_cache.reset_cache()
    jax.monitoring.register_event_listener(listen)
    yield tmp_path / "xla", hits
    jax.monitoring.unregister_event_listener(listen)
    jax.config.update("jax_compilation_cache_dir", None)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", min_time)
    compilation_cache.reset_cache()


def test_cli_train_evaluate_plot(tmp_path, capsys, compile_cache):
    run, (cache, hits) = tmp_path / "run", compile_cache
    args = ["train", "--env", "InvertedPendulum", "--model", "nervenet", "--seeds", "0,1",
            "--total-steps", "256", "--num-envs", "8", "--unroll-length", "16",
            "--num-minibatches", "2", "--update-epochs", "1", "--prop-steps", "2",
            "--profile", "fast", "--max-episode-steps", "20", "--reset-pool", "4",
            "--checkpoint-every", "1", "--keep-snapshots", "--compile-cache", str(cache),
            "--no-progress"]
    assert main(args + ["--out", str(run)]) == 0
    out = capsys.readouterr().err
    assert "compiled the training program (a start and a call of 2 iterations)" in out
    # one call of both iterations: the checkpoint due after iteration 1 is saved after the call
    for s in (0, 1):
        assert [p.name for p in (run / f"seed{s}" / "snapshots").iterdir()] == ["step0000000256"]
    # no host callbacks: the cache keeps both programs, and the same run again loads them
    programs = sorted(p.name.split("-")[0] for p in cache.iterdir())
    assert "jit_run" in programs and len(programs) >= 2, programs
    assert not hits
    assert main(args + ["--out", str(tmp_path / "again")]) == 0
    assert len(hits) >= 2
    capsys.readouterr()
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["config"]["env"]["name"] == "InvertedPendulum" and cfg["seeds"] == [0, 1]
    assert cfg["target_steps"] == 256
    for s in (0, 1):
        lines = (run / f"seed{s}" / "metrics.jsonl").read_text().splitlines()
        rows = [json.loads(x) for x in lines]
        assert len(rows) == 2 and rows[-1]["env_steps"] == 256
        assert (run / f"seed{s}" / "checkpoint.npz").is_file()
    # JSON out (zero-shot on other bodies: the MLP-Bind and shipped-checkpoint tests)
    assert main(["evaluate", str(run), "--env", "InvertedPendulum", "--episodes", "3",
                 "--max-steps", "10", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("reward_mean", "reward_std", "reward_max", "distance_mean", "distance_std"):
        assert np.isfinite(result[key])
    assert result["episodes"] == 3 and result["env"] == "InvertedPendulum"
    assert main(["plot", str(run), "--out", str(tmp_path / "curve.png")]) == 0
    assert (tmp_path / "curve.png").stat().st_size > 1000
    # a run stopped early has no best/: finalize picks it from the seeds' checkpoints
    import shutil

    from nervenet_jax.driver import finalize

    best = checkpoint.load(run / "best").meta["seed"]
    shutil.rmtree(run / "best")
    assert finalize(run) == best and checkpoint.load(run / "best").meta["seed"] == best
    # resume: both seeds continue from their checkpoints; with a vanishing learning rate the
    # parameters stay where they were, and the step count goes on from 256. As one program
    # that reports by host callbacks (--iterations-per-call 0).
    more = tmp_path / "more"
    assert main(["train", "--resume", str(run), "--total-steps", "128", "--learning-rate",
                 "1e-12", "--checkpoint-every", "1", "--keep-snapshots", "--out", str(more),
                 "--iterations-per-call", "0", "--compile-cache", str(cache),
                 "--no-progress"]) == 0
    out = capsys.readouterr().err
    assert "compiled the training program (the whole run as one program)" in out
    assert "resuming" in out and "settings changed from the checkpoint's: learning_rate" in out
    assert "-> 1e-12" in out and "value function" not in out
    # Adam's moments carry over; the changed learning rate restarts at its new value
    assert "learning rate restarted at 1e-12" in out and "KL coefficient 0." in out
    for s in (0, 1):
        before, after = checkpoint.load(run / f"seed{s}"), checkpoint.load(more / f"seed{s}")
        assert after.meta["env_steps"] == 384 and after.config.run.total_steps == 128
        # 2 + 1 iterations of 1 epoch x 2 minibatches: the step count went on from 4 to 6
        counts = [int(x) for x in jax.tree_util.tree_leaves(after.optimizer.opt_state)
                  if np.ndim(x) == 0 and np.issubdtype(np.asarray(x).dtype, np.integer)]
        assert counts and set(counts) == {6}
        assert float(after.optimizer.lr) <= 1.5e-12  # adapted from 1e-12, not the old rate
        # --keep-snapshots: the periodic checkpoint is also kept under its step count
        snap = checkpoint.load(more / f"seed{s}" / "snapshots" / "step0000000384")
        assert snap.meta["env_steps"] == 384
        lines = (more / f"seed{s}" / "metrics.jsonl").read_text().splitlines()
        rows = [json.loads(x) for x in lines]
        assert [r["env_steps"] for r in rows] == [384]
        for a, b in zip(jax.tree_util.tree_leaves(before.params),
                        jax.tree_util.tree_leaves(after.params)):
            np.testing.assert_allclose(a, b, atol=1e-6)
    assert main(["train", "--resume", str(run), "--env", "Swimmer", "--total-steps", "128",
                 "--out", str(tmp_path / "x")]) == 2
    assert "nervenet-jax transfer" in capsys.readouterr().err


def test_checkpoint_keeps_the_optimiser_and_resume_picks_what_carries_over(tmp_path):
    from nervenet_jax.driver import resume_start
    from nervenet_jax.factory import make_setup
    from nervenet_jax.factory import optimizer as make_optimizer
    from nervenet_jax.ppo import OptimizerState, init_stats
    from nervenet_jax.train import stack_inits

    setup = make_setup(TINY)
    params = setup.network.init(jax.random.PRNGKey(0))
    stats = init_stats(setup.padded.observation_size)
    opt_state = make_optimizer(TINY).init(params)
    # a moment that is not zero, to see it come back
    opt_state = jax.tree_util.tree_map(lambda x: x + 0.25 if x.dtype == jnp.float32 else x + 7,
                                       opt_state)
    opt = OptimizerState(opt_state, jnp.float32(2.5e-5), jnp.float32(0.4))
    checkpoint.save(tmp_path / "new", TINY, params, stats, optimizer=opt, seed=0)
    checkpoint.save(tmp_path / "old", TINY, params, stats, seed=0)
    new, old = checkpoint.load(tmp_path / "new"), checkpoint.load(tmp_path / "old")
    assert old.optimizer is None
    for a, b in zip(jax.tree_util.tree_leaves(opt), jax.tree_util.tree_leaves(new.optimizer),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    # dropping the optimiser state keeps the rest as it was, and is done once
    slim = tmp_path / "slim"
    checkpoint.save(slim, TINY, params, stats, optimizer=opt, seed=0)
    assert checkpoint.drop_optimizer(slim) and not checkpoint.drop_optimizer(slim)
    dropped = checkpoint.load(slim)
    assert dropped.optimizer is None and dropped.meta == new.meta
    for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(dropped.params),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    # the same settings: the adapted learning rate and KL coefficient go on
    start, note = resume_start(TINY, new)
    assert float(start.optimizer.lr) == pytest.approx(2.5e-5) and "adapted" in note
    assert float(start.optimizer.kl_coef) == pytest.approx(0.4)
    # a new learning rate or schedule restarts the rate; new KL settings restart the coefficient
    start, note = resume_start(TINY.replace(lr_schedule="linear", kl_target=0.002),
                               new)
    assert float(start.optimizer.lr) == pytest.approx(TINY.ppo.learning_rate)
    assert float(start.optimizer.kl_coef) == pytest.approx(TINY.ppo.kl_coef) and "restarted" in note
    assert jax.tree_util.tree_leaves(start.optimizer.opt_state)[0] is not None
    start, note = resume_start(TINY, old)
    assert start.optimizer is None and "afresh" in note
    with pytest.raises(ValueError, match="optimiser state"):
        stack_inits([resume_start(TINY, new)[0], resume_start(TINY, old)[0]])
    both = stack_inits([resume_start(TINY, new)[0]] * 2)
    assert both.optimizer.lr.shape == (2,)


def test_cli_mlp_checkpoint_needs_a_transfer_scheme(tmp_path, capsys):
    from nervenet_jax.factory import make_setup

    cfg = TINY.replace(model="mlp")
    setup = make_setup(cfg)
    params = setup.network.init(jax.random.PRNGKey(0))
    from nervenet_jax.ppo import init_stats

    checkpoint.save(tmp_path / "mlp", cfg, params, init_stats(setup.env.observation_size))
    assert main(["evaluate", str(tmp_path / "mlp"), "--env", "SnakeFour", "--episodes", "2",
                 "--max-steps", "5"]) == 2
    assert "--transfer mlpaa" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "mlp"), "--env", "SnakeFour", "--episodes", "2",
                 "--max-steps", "5", "--transfer", "mlpp", "--json"]) == 0


def test_cli_mlp_bind_trains_and_runs_zero_shot_on_a_longer_snake(tmp_path, capsys):
    """--model mlp-bind's training program builds (lowered, not compiled), and its checkpoint
    drives SnakeFive as it is: no transfer scheme, its weights being the node kinds'."""
    from nervenet_jax.factory import make_setup
    from nervenet_jax.ppo import init_stats

    cfg = TINY.replace(model="mlp-bind")
    jax.jit(make_train(cfg)).lower(jax.random.PRNGKey(0))
    setup = make_setup(cfg)
    params = setup.network.init(jax.random.PRNGKey(0))
    checkpoint.save(tmp_path / "bind", cfg, params, init_stats(setup.env.observation_size))
    assert checkpoint.load(tmp_path / "bind").config.network.model == "mlp-bind"
    assert main(["evaluate", str(tmp_path / "bind"), "--env", "SnakeFive", "--episodes", "2",
                 "--max-steps", "5", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["env"] == "SnakeFive" and np.isfinite(result["reward_mean"])
    assert main(["train", "--env", "SnakeThree,SnakeFour", "--model", "mlp-bind"]) == 2
    assert "drives one body" in capsys.readouterr().err


@pytest.mark.parametrize("argv,message", [
    (["train", "--total-steps", "0"], "--total-steps must be positive"),
    (["train", "--num-envs", "0"], "--num-envs must be positive"),
    (["train", "--unroll-length", "0"], "--unroll-length must be positive"),
    (["train", "--env", "Nope"], "known environments"),
    (["train", "--env", "SnakeThree", "--checkpoint-every", "0", "--keep-snapshots"],
     "pass --checkpoint-every N"),
    (["train", "--num-envs", "6", "--unroll-length", "3", "--num-minibatches", "4"],
     "divisible"),
    (["train", "--num-envs", "3", "--unroll-length", "1", "--num-minibatches", "4"],
     "--num-minibatches"),
    (["train", "--kl-coef", "0"], "--no-adaptive-kl-coef"),
    (["evaluate", "/no/such/run"], "no checkpoint found"),
    (["graph", "/no/such.xml"], "neither a known environment"),
    (["evaluate", "random", "--env", "Nope"], "known environments"),
])
def test_cli_bad_input_exits_2_with_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_cli_graph_and_envs(tmp_path, capsys):
    assert main(["envs", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"]: r["observation_size"] for r in rows}["CentipedeSix"] == 139
    assert main(["graph", "CentipedeFour", "--json", "--plot", str(tmp_path / "g.png")]) == 0
    g = json.loads(capsys.readouterr().out)
    assert g["num_nodes"] == 11 and g["num_edges"] == 10
    assert (tmp_path / "g.png").is_file()


def test_cli_transfer_from_the_shipped_checkpoint(root, tmp_path, capsys):
    ck = root / "checkpoints" / "nervenet" / "SnakeThree"
    assert main(["transfer", "--from", str(ck), "--to", "SnakeFour", "--episodes", "2",
                 "--max-steps", "5", "--out", str(tmp_path)]) == 0
    table = json.loads((tmp_path / "transfer.json").read_text())
    assert table["source"] == "SnakeThree" and table["model"] == "nervenet"
    schemes = {(r["target"], r["scheme"]) for r in table["rows"]}
    assert schemes == {("SnakeFour", "nervenet"), ("SnakeFour", "random")}
    assert all(r["episodes"] == 2 for r in table["rows"])


def test_heat_map_of_a_table(tmp_path):
    from nervenet_jax.plotting import plot_table

    values = np.array([[1.0, np.nan], [-3.0, 250.0]])
    out = plot_table(values, ["a -> b", "a -> c"], ["NerveNet", "MLPAA"], tmp_path / "t.png")
    assert out.stat().st_size > 1000


def test_scratch_runs_share_their_models_colour(root, tmp_path):
    from nervenet_jax.plotting import plot_finetune, run_style

    ft = root / "benchmarks" / "results" / "finetune"
    tables = [ft / f"centipede_4_to_cp6_{m}_3seeds.json" for m in ("nervenet", "mlp", "treenet")]
    runs = [ft / f"centipede_4_to_cp6_{m}_scratch" for m in ("mlp", "treenet")]
    assert plot_finetune(tables, tmp_path / "ft.png", runs).stat().st_size > 1000
    colours = {"model:mlp": "C5"}
    assert run_style(runs[0], colours) == ("C5", "CpCentipedeSix mlp, from scratch (1 seed)",
                                           True)
    colour, label, dashed = run_style(runs[1], colours)  # no table of its model: a new colour
    assert colour != "C5" and colours["centipede_4_to_cp6_treenet"] == colour
    assert label.startswith("CpCentipedeSix treenet, from scratch") and dashed


def test_vmapped_finetune_reports_the_seeds_mean(root):
    """The GPU path of ``transfer``: the seeds vmapped, one progress line per iteration."""
    from nervenet_jax.transfer import finetune

    ck = root / "checkpoints" / "nervenet" / "SnakeThree"
    ckpts = [checkpoint.load(ck / f"seed{s}") for s in (1, 4)]  # folders named by training seed
    lines: list[str] = []
    out = finetune(ckpts, "SnakeFour", None, 256, 0, None, labels=[1, 4], log=lines.append,
                   batching="vmap", overrides={"num_envs": 8, "unroll_length": 16,
                                               "num_minibatches": 2, "update_epochs": 1,
                                               "max_episode_steps": 20, "reset_pool": 4,
                                               "profile": "fast", "value_warmup": 0})
    assert "2 run(s) x 2 iterations of 128 steps, vmapped" in lines[0]
    last = next(x for x in lines if "iteration 2/2" in x)
    mean = float(re.search(r"256 steps per run, mean return (-?\d+\.\d)", last).group(1))
    ends = [c[-1][1] for c in out["curves"]]  # each seed's return at the last iteration
    assert mean == pytest.approx(np.mean(ends), abs=0.06)
    assert not any("iteration 3/2" in x for x in lines)


def test_progress_return_is_the_latest_finished_episodes():
    """Snake episodes end every ~16 iterations: the line shows the last ones, not NaN."""
    from nervenet_jax.transfer import _last_return, _mean_return

    nan = float("nan")
    run0 = [dict(iteration=1, episode_return=nan), dict(iteration=2, episode_return=10.0),
            dict(iteration=3, episode_return=nan), dict(iteration=4, episode_return=nan)]
    run1 = [dict(iteration=1, episode_return=nan), dict(iteration=2, episode_return=nan),
            dict(iteration=3, episode_return=30.0), dict(iteration=4, episode_return=nan)]
    assert np.isnan(_last_return(run0, 1))
    assert _last_return(run0, 4) == 10.0
    assert np.isnan(_last_return(run1, 2))  # no episode ended yet
    assert _mean_return({0: run0, 1: run1}, 2) == 10.0  # run 1 has none yet: left out
    assert _mean_return({0: run0, 1: run1}, 4) == 20.0
    assert _mean_return({0: run0, 1: run1}, 3) == 20.0


def test_cli_transfer_finetunes_seeds_against_scratch(root, tmp_path, capsys):
    ck = root / "checkpoints" / "nervenet" / "SnakeThree"
    argv = ["transfer", "--from", str(ck), "--to", "SnakeFour", "--episodes", "2",
            "--max-steps", "5", "--out", str(tmp_path), "--finetune-steps", "256",
            "--finetune-num-envs", "8", "--finetune-unroll-length", "16",
            "--finetune-num-minibatches", "2", "--finetune-update-epochs", "1",
            "--finetune-max-episode-steps", "20", "--finetune-reset-pool", "4",
            "--finetune-profile", "fast", "--finetune-value-warmup", "0", "--seeds", "1,5",
            "--scratch", "--compile-cache", "none"]
    assert main(argv) == 0
    err = capsys.readouterr().err  # progress lines on stderr, the table on stdout
    assert "[transfer] zero-shot SnakeFour nervenet seed 5: reward" in err
    assert ("fine-tuning and from scratch SnakeFour: 4 run(s) x 2 iterations of 128 steps, one "
            "after another in one program (CPU) (in calls of 2 iterations, compiled first)") in err
    assert "fine-tuning and from scratch SnakeFour: done in" in err
    # the settings line: flags marked, the others from the checkpoint's last run
    own = checkpoint.load(ck / "seed1").config
    assert ("fine-tuning and from scratch SnakeFour: settings profile=fast*, num_envs=8*, "
            f"unroll_length=16*, learning_rate={own.ppo.learning_rate}, "
            f"lr_schedule={own.ppo.lr_schedule}, gae_lambda={own.ppo.gae_lambda}, "
            "value_warmup=0*") in err
    # iterations count from 1; on CPU the runs go one after another and each reports
    assert re.search(r"SnakeFour: iteration 2/2, run 4/4 \(seed 5 from scratch\), 256 steps, "
                     r"return -?\d+\.\d", err)  # episodes (20 steps) have ended by then
    assert "iteration 3/2" not in err
    table = json.loads((tmp_path / "transfer.json").read_text())
    assert table["seeds"] == [1, 5]
    row = next(r for r in table["rows"] if r["scheme"] == "nervenet")
    shots = [r["reward_mean"] for r in row["per_seed"]]
    assert [r["seed"] for r in row["per_seed"]] == [1, 5]
    assert row["reward_mean"] == pytest.approx(np.mean(shots))
    ft = row["finetune"]
    assert [x for x, _ in ft["curve"]] == [128, 256] == [x for x, _ in ft["scratch_curve"]]
    assert ft["seeds"] == [1, 5] and len(ft["curves"]) == 2 == len(ft["scratch_curves"])
    assert ft["curves"][0] != ft["curves"][1]  # two pre-trained seeds, two runs
    for i, (_, y) in enumerate(ft["curve"]):  # the curve is the mean of the seeds' curves
        ys = [c[i][1] for c in ft["curves"] if c[i][1] is not None]
        assert (y is None) == (not ys) and (y is None or y == pytest.approx(np.mean(ys)))
    assert ft["curves"] != ft["scratch_curves"]  # pre-trained weights, not a fresh start
    assert main(["plot", str(tmp_path), "--out", str(tmp_path / "ft.png")]) == 0
    assert (tmp_path / "ft.png").stat().st_size > 1000
    # a table and run folders (here the fine-tuning run's own seed metrics) on one figure
    run = str(tmp_path / "finetune-SnakeFour-nervenet")
    assert main(["plot", str(tmp_path), run, "--out", str(tmp_path / "mixed.png")]) == 0
    assert (tmp_path / "mixed.png").read_bytes() != (tmp_path / "ft.png").read_bytes()
    assert main(["plot", str(tmp_path), run, "--metric", "kl",
                 "--out", str(tmp_path / "bad.png")]) == 2
    assert "episode returns only" in capsys.readouterr().err
    assert not (tmp_path / "bad.png").exists()
    for seed in (1, 5):
        tuned = checkpoint.load(tmp_path / "finetune-SnakeFour-nervenet" / f"seed{seed}")
        assert tuned.config.env.name == "SnakeFour" and tuned.config.run.num_envs == 8
        assert tuned.config.perf.reset_pool == 4  # a fine-tuning flag, not the checkpoint's 0
        assert tuned.config.env.profile == "fast"  # the shipped agents were last trained faithful
        assert tuned.meta["seed"] == seed and tuned.meta["source"] == "SnakeThree"
    with pytest.raises(SystemExit) as err:  # the network's shape is not a fine-tuning flag
        main(argv[:-1] + ["--finetune-hidden", "32"])
    assert err.value.code == 2
    assert main(argv[:-3] + ["--seeds", "7"]) == 2
    assert "no checkpoint for seed(s) [7]" in capsys.readouterr().err


def test_transfer_sources_default_to_the_best_checkpoint(root):
    from nervenet_jax import transfer

    ck = root / "checkpoints" / "nervenet" / "SnakeThree"
    ckpts, labels = transfer.load_sources(str(ck))
    assert len(ckpts) == 1 and labels == [int(ckpts[0].meta["seed"])]
    assert len(transfer.load_sources(str(ck), "all")[0]) == 3


def test_shipped_checkpoints_are_listed_and_drive_a_larger_body(root, capsys):
    """Every shipped folder: its config matches its place, its seeds are named by training
    seed, its default seed (seeds.json) is the best own-body reward of the committed record and
    is what the folder resolves to, and it is listed in checkpoints/README.md."""
    shipped = root / "checkpoints"
    listing = (shipped / "README.md").read_text()
    own = {}
    for family in ("centipede", "snake"):
        cells = json.loads((root / "benchmarks" / "results" /
                            f"zero_shot_{family}.json").read_text())["cells"]
        for key, cell in cells.items():
            column, src, dst, seed, episodes = key.split("|")
            if src == dst and episodes == "100" and cell.get("checkpoint"):
                own[cell["checkpoint"]] = cell["reward_mean"]
    folders = sorted({f.parent.parent for f in shipped.glob("*/*/seed*/checkpoint.npz")})
    found = set()
    for folder in folders:
        model, env = folder.parts[-2], folder.parts[-1]
        rel = folder.relative_to(shipped).as_posix()
        assert f"`{rel}`" in listing or f"`{rel}/" in listing, f"{rel} is not in the listing"
        seeds = json.loads((folder / checkpoint.SEEDS_FILE).read_text())
        for f in sorted(folder.glob("seed*/checkpoint.npz")):
            meta = checkpoint.read_meta(f)
            cfg = TrainConfig.from_dict(meta["config"])
            # nervenet-undirected/ holds nervenet agents, mlp-sharing/ mlp-sharing ones
            assert cfg.network.model in (model, model.split("-")[0]), f
            # a folder of one body is named by it; one of several bodies by their set: Walkers
            # for the five walkers, else the family once and each body's size
            # (CentipedeFourSixEight)
            names = list(cfg.env.names)
            prefix = os.path.commonprefix(names)
            set_name = prefix + "".join(n[len(prefix):] for n in names)
            assert cfg.env.name == env or (cfg.env.multi and env in ("Walkers", set_name)), f
            assert f.parent.name == f"seed{meta['seed']}", f
            path = f.relative_to(root).as_posix()
            if path in own:
                assert seeds["own_body_reward"][str(meta["seed"])] == round(own[path], 1)
        rewards = seeds["own_body_reward"]
        assert rewards[str(seeds["default"])] == max(rewards.values())
        assert checkpoint.resolve(folder).parent.name == f"seed{seeds['default']}"
        found.add((model, env))
    for model in ("nervenet", "mlp", "treenet"):
        assert {(model, e) for e in ("CentipedeFour", "CentipedeSix", "SnakeThree",
                                      "SnakeFour")} <= found
    ck = root / "checkpoints" / "nervenet" / "CentipedeSix"
    assert main(["evaluate", str(ck), "--env", "CentipedeEight", "--episodes", "2",
                 "--max-steps", "10", "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["env"] == "CentipedeEight" and res["episodes"] == 2
    assert np.isfinite(res["reward_mean"]) and 1 <= res["length_mean"] <= 10


def test_a_format_1_checkpoint_loads_and_a_saved_one_is_format_2(root, tmp_path):
    """Shipped checkpoints are format 1 (a flat config); what this version writes is format 2
    (the config in blocks); both load to the same network and config."""
    old = root / "checkpoints" / "nervenet" / "SnakeThree" / "seed4"
    meta = checkpoint.read_meta(old / checkpoint.FILENAME)
    assert meta["format"] == 1 and "prop_steps" in meta["config"]
    ck = checkpoint.load(old)
    new = checkpoint.save(tmp_path, ck.config, ck.params, ck.obs_stats, seed=4)
    again = checkpoint.load(new)
    assert checkpoint.read_meta(new)["format"] == 2 and again.config == ck.config
    assert checkpoint.read_meta(new)["config"]["network"]["prop_steps"] == 2
    for a, b in zip(jax.tree_util.tree_leaves(ck.params), jax.tree_util.tree_leaves(again.params),
                    strict=True):
        np.testing.assert_array_equal(a, b)


def test_plot_reads_gzipped_metrics(tmp_path):
    """Committed run records keep large metrics gzipped; they read as the plain ones do."""
    import gzip

    from nervenet_jax.plotting import read_metrics

    rows = [{"env_steps": 128 * (i + 1), "episode_return": float(i)} for i in range(3)]
    text = "".join(json.dumps(r) + "\n" for r in rows)
    for name, data in (("plain", text.encode()), ("packed", gzip.compress(text.encode()))):
        (tmp_path / name / "seed0").mkdir(parents=True)
        suffix = ".gz" if name == "packed" else ""
        (tmp_path / name / "seed0" / f"metrics.jsonl{suffix}").write_bytes(data)
    assert read_metrics(tmp_path / "packed") == read_metrics(tmp_path / "plain") == {"seed0": rows}
    with pytest.raises(ValueError, match="no metrics"):
        read_metrics(tmp_path)
