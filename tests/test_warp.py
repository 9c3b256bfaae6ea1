"""``envs.make(name, physics_impl="warp")``: MuJoCo Warp's kernels, called from the XLA
program, step a single environment of each family as MJX's JAX implementation does (contact
forces included). Run where warp-lang is installed (a GPU machine, or a CPU one: Warp compiles
its kernels for the CPU too), alone and in batches (one contact buffer for the batch)."""

from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from nervenet_jax import envs

needs_warp = pytest.mark.skipif(not envs.warp_installed(), reason="warp-lang is not installed")


def test_an_unknown_implementation_is_refused():
    with pytest.raises(ValueError, match="unknown physics implementation"):
        envs.make("SnakeThree", physics_impl="cuda")


FAMILIES = ("CentipedeFour", "CpCentipedeSix", "SnakeThree", "WalkerHopper", "Ant")


@needs_warp
@pytest.mark.parametrize("profile", ["faithful", "fast"])
@pytest.mark.parametrize("name", FAMILIES)
def test_warp_steps_as_c_mujoco(name, profile):
    """Every family on both profiles: six env steps, each C MuJoCo's ``mj_step`` from Warp's
    own state and control, agree to float32 round-off in positions, velocities and the
    bodies' contact forces (``mj_rnePostConstraint``), the feet's contacts included.

    Measured: positions within 4e-7, velocities within 3e-6 relative, contact forces within
    4e-5 of the largest. Under ``fast`` (4 solver iterations) MJX's JAX solver parts from C
    MuJoCo once the feet land (CentipedeFour's velocities 89% apart after three env steps);
    Warp's does not, which is why this test holds Warp to C MuJoCo, not to the JAX step."""
    env = envs.make(name, profile=profile, physics_impl="warp")
    m = env.mj_model
    state, step = jax.jit(env.reset)(jax.random.PRNGKey(3)), jax.jit(env.step)
    rng = np.random.default_rng(0)
    contacts = 0
    for _ in range(6):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = np.asarray(state.data.qpos), np.asarray(state.data.qvel)
        state = step(state, jnp.asarray(rng.uniform(-1, 1, env.action_size), jnp.float32))
        d.ctrl[:] = np.asarray(state.data.ctrl)
        for _ in range(env.frame_skip):
            mujoco.mj_step(m, d)
        mujoco.mj_rnePostConstraint(m, d)
        contacts += d.ncon
        np.testing.assert_allclose(np.asarray(state.data.qpos), d.qpos, atol=1e-5)
        qvel = np.asarray(state.data.qvel)
        assert np.linalg.norm(qvel - d.qvel) <= 1e-4 * max(np.linalg.norm(d.qvel), 1.0)
        if env.reads_contact_forces:
            cfrc = np.asarray(state.data._impl.cfrc_ext)
            assert np.abs(cfrc - d.cfrc_ext).max() <= 2e-4 * max(np.abs(d.cfrc_ext).max(), 1.0)
    if "Centipede" in name:
        assert contacts > 0  # the feet landed within the six steps


@needs_warp
@pytest.mark.parametrize("name,profile", [("CentipedeFour", "faithful"), ("SnakeThree", "faithful"),
                                          ("WalkerHopper", "fast"), ("Ant", "fast")])
def test_warp_steps_as_the_jax_implementation(name, profile):
    """From the same reset, three steps under the same random actions (before two solvers'
    contact answers part the trajectories): positions, rewards and observations (contact
    forces among them) agree with MJX's JAX step, so the tasks read Warp's data as they read
    the JAX step's."""
    jx = envs.make(name, profile=profile)
    wp = envs.make(name, profile=profile, physics_impl="warp")
    assert wp.mjx_model.impl.value == "warp"
    a, b = jax.jit(jx.reset)(jax.random.PRNGKey(3)), jax.jit(wp.reset)(jax.random.PRNGKey(3))
    # the same body pose (MJX's JAX forward also writes the root quaternion back normalised)
    np.testing.assert_allclose(np.asarray(b.data.xpos), np.asarray(a.data.xpos), atol=1e-4)
    np.testing.assert_allclose(np.asarray(b.obs), np.asarray(a.obs), atol=0.1)
    step_a, step_b = jax.jit(jx.step), jax.jit(wp.step)
    rng = np.random.default_rng(0)
    contact = []
    for _ in range(3):
        action = jnp.asarray(rng.uniform(-1, 1, jx.action_size), jnp.float32)
        a, b = step_a(a, action), step_b(b, action)
        # as MJX against C MuJoCo (tests/test_envs.py): contacts are solved differently, so
        # positions and rewards agree tightly, velocities and contact forces in the aggregate
        np.testing.assert_allclose(np.asarray(b.data.qpos), np.asarray(a.data.qpos), atol=5e-2)
        qvel_a, qvel_b = np.asarray(a.data.qvel), np.asarray(b.data.qvel)
        assert np.linalg.norm(qvel_b - qvel_a) / np.linalg.norm(qvel_a) < 0.15
        assert abs(float(b.reward) - float(a.reward)) < 0.05, (float(b.reward), float(a.reward))
        assert np.mean(np.abs(np.asarray(b.obs) - np.asarray(a.obs))) < 0.15
        contact.append((float(a.metrics["contact_cost"]), float(b.metrics["contact_cost"])))
    if name == "CentipedeFour":  # the feet land: Warp's step computed the contact forces
        assert any(cb > 0 for _, cb in contact), contact
    np.testing.assert_allclose(*zip(*contact), rtol=0.2, atol=1e-5)


@needs_warp
def test_a_batch_of_warp_environments_steps_as_the_jax_batch():
    """A batch under auto-reset with a reset pool, through episode ends: Warp's shared contact
    buffer is laid out for the batch, and the rewards follow MJX's JAX batch."""
    n, pool_size = 3, 2
    out = {}
    for impl in ("jax", "warp"):
        env = envs.make("CentipedeFour", profile="fast", max_steps=3, physics_impl=impl)
        batch = envs.Batched(envs.AutoReset(env))
        states, pool = batch.begin(jax.random.PRNGKey(0), n, pool_size)
        step = jax.jit(batch.step)
        rewards = []
        for i in range(5):
            action = jnp.asarray(np.random.default_rng(i).uniform(-1, 1, (n, env.action_size)),
                                 jnp.float32)
            states = step(states, action, pool)
            rewards.append(np.asarray(states.reward))
        out[impl] = np.array(rewards), states
    one_world = envs.make("CentipedeFour", profile="fast", physics_impl="warp")
    per_world = one_world.blank_data(one_world.mjx_model)._impl.naconmax
    assert out["warp"][1].data._impl.naconmax == n * per_world
    assert out["warp"][1].data.qpos.shape[0] == n
    np.testing.assert_array_equal(np.asarray(out["warp"][1].info["steps"]),
                                  np.asarray(out["jax"][1].info["steps"]))  # 5 = 3 + 2: reset
    np.testing.assert_allclose(out["warp"][0], out["jax"][0], atol=0.05)


@needs_warp
def test_training_under_warp_sizes_the_contact_buffer_for_the_vmapped_seeds():
    from nervenet_jax import TrainConfig, factory
    from nervenet_jax.driver import run_training

    cfg = TrainConfig.from_flat(env="SnakeThree", model="mlp", physics_impl="warp",
                                profile="fast", num_envs=4, unroll_length=4, num_minibatches=2,
                                update_epochs=1, total_steps=32, seeds=(0, 1), reset_pool=3)
    setup = factory.make_setup(cfg)
    assert setup.envs[0].physics_impl == "warp" and setup.batcheds[0].runs == 2
    res = run_training(cfg)
    losses = [row["loss"] for seed in (0, 1) for row in res["rows"][seed]]
    assert len(losses) == 4 and np.all(np.isfinite(losses)), losses
    params = [jax.tree_util.tree_leaves(res["seeds"][s]["params"])[0] for s in (0, 1)]
    assert not np.allclose(params[0], params[1])  # two seeds, two runs


@needs_warp
def test_several_bodies_train_in_one_program_under_warp():
    """Each body of a several-body program has its own Warp batch and contact buffer."""
    from nervenet_jax import TrainConfig, factory
    from nervenet_jax.driver import run_training

    cfg = TrainConfig.from_flat(env="WalkerHopper,SnakeThree", model="nervenet", prop_steps=2,
                                physics_impl="warp", profile="fast", num_envs=2,
                                unroll_length=4, num_minibatches=2, update_epochs=1,
                                total_steps=16, reset_pool=2, max_episode_steps=10)
    setup = factory.make_setup(cfg)
    assert [e.physics_impl for e in setup.envs] == ["warp", "warp"]
    res = run_training(cfg)
    rows = res["rows"][0]
    assert len(rows) == 2 and all(np.isfinite(r["loss"]) for r in rows), rows
    assert {"WalkerHopper/episode_return", "SnakeThree/episode_return"} <= set(rows[-1])


@needs_warp
def test_warp_batches_refuse_map():
    env = envs.make("SnakeThree", physics_impl="warp")
    with pytest.raises(ValueError, match="vmap"):
        envs.Batched(envs.AutoReset(env), "map")


@needs_warp
def test_randomised_physics_under_warp_steps_as_under_the_jax_step():
    """Under ``randomize`` each environment of a Warp batch steps its own drawn masses, gears
    and frictions (batched model fields through vmap, as MuJoCo Playground randomises): from
    the same keys, the same draws and the same positions as MJX's JAX step, and far from the
    nominal body's.

    Measured (WalkerHopper, ``fast``, 3 envs, 4 env steps, Warp's CPU kernels): positions
    within 3e-8 of the JAX step's, up to 0.024 from the nominal body's."""
    spec = "mass=0.5:1.5,gear=0.5:2.0,friction=0.5:1.5"
    n, pool_size = 3, 2
    qpos, physics = {}, {}
    for impl, randomize in (("jax", spec), ("warp", spec), ("warp", None)):
        env = envs.make("WalkerHopper", profile="fast", physics_impl=impl, randomize=randomize)
        batch = envs.Batched(envs.AutoReset(env))
        states, pool = batch.begin(jax.random.PRNGKey(0), n, pool_size)
        step = jax.jit(batch.step)
        action = jnp.asarray(np.random.default_rng(1).uniform(-1, 1, (n, env.action_size)),
                             jnp.float32)
        for _ in range(4):
            states = step(states, action, pool)
        qpos[impl, randomize] = np.asarray(states.data.qpos)
        if randomize:
            physics[impl] = {k: np.asarray(v) for k, v in states.info["physics"].items()}
    for k, v in physics["jax"].items():
        np.testing.assert_array_equal(physics["warp"][k], v)
        assert np.unique(v).size == n  # every environment its own draw
    warp, jx, nominal = qpos["warp", spec], qpos["jax", spec], qpos["warp", None]
    np.testing.assert_allclose(warp, jx, atol=1e-4)
    assert np.abs(warp - nominal).max() > 100 * max(np.abs(warp - jx).max(), 1e-6)


def test_the_config_refuses_warp_where_it_is_missing(monkeypatch):
    from nervenet_jax import TrainConfig

    with pytest.raises(ValueError, match="unknown env setting 'cuda'"):
        TrainConfig.from_flat(physics_impl="cuda").validate()
    monkeypatch.setattr(envs.base, "warp_installed", lambda: False)
    with pytest.raises(ValueError, match="pip install 'nervenet-jax\\[warp\\]'"):
        TrainConfig.from_flat(physics_impl="warp").validate()


def test_auto_picks_warp_on_a_gpu_where_it_is_installed(monkeypatch):
    """``physics_impl`` ``auto`` (the default): MuJoCo Warp on a GPU with warp-lang, MJX's JAX
    step on a CPU or without Warp; a config resolves it before a run records it."""
    from nervenet_jax import TrainConfig, factory

    assert TrainConfig().env.physics_impl == "auto"
    assert envs.pick_physics_impl("warp") == "warp" and envs.pick_physics_impl("jax") == "jax"
    monkeypatch.setattr(envs.base, "warp_installed", lambda: True)
    monkeypatch.setattr(envs.base.jax, "default_backend", lambda: "cpu")
    assert envs.pick_physics_impl("auto") == "jax"
    monkeypatch.setattr(envs.base.jax, "default_backend", lambda: "gpu")
    assert envs.pick_physics_impl("auto") == "warp"
    randomised = TrainConfig.from_flat(env="SnakeThree", randomize="mass=0.8:1.2")
    assert randomised.resolved().env.physics_impl == "warp"  # batched model fields
    cfg = TrainConfig.from_flat(env="SnakeThree")
    assert cfg.resolved().env.physics_impl == "warp"
    assert cfg.replace(physics_impl="jax").resolved().env.physics_impl == "jax"
    monkeypatch.setattr(envs.base, "warp_installed", lambda: False)
    assert envs.pick_physics_impl("auto") == "jax"
    setup = factory.make_setup(cfg.replace(num_envs=2))  # where Warp is missing: the JAX step
    assert setup.envs[0].physics_impl == "jax"


def test_a_checkpoint_from_before_physics_impl_says_jax():
    """A stored config without ``physics_impl`` was stepped by the JAX implementation (a
    resumed run stays on it); a stored ``auto`` or ``warp`` is kept."""
    from nervenet_jax import TrainConfig, checkpoint

    old = TrainConfig.from_flat(env="SnakeThree").to_dict()
    del old["env"]["physics_impl"]
    assert checkpoint.stored_config(old).env.physics_impl == "jax"
    flat = {k: v for k, v in TrainConfig().flat().items() if k != "physics_impl"}
    assert checkpoint.stored_config(flat).env.physics_impl == "jax"
    for impl in ("auto", "warp"):
        kept = TrainConfig.from_flat(physics_impl=impl).to_dict()
        assert checkpoint.stored_config(kept).env.physics_impl == impl
    walkers = Path(__file__).resolve().parents[1] / "checkpoints" / "nervenet" / "Walkers"
    assert checkpoint.load(walkers).config.env.physics_impl == "jax"  # trained before
