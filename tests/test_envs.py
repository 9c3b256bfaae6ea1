"""MJX environments: interface, flags, wrappers and parity with C MuJoCo."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from nervenet_jax import envs

MAX_STEPS = 4


@pytest.fixture(scope="module")
def centipede(quick_jit):
    env = envs.make("CentipedeFour", max_steps=MAX_STEPS)
    return env, quick_jit(env.reset), quick_jit(env.step)


@pytest.fixture(scope="module")
def batched(quick_jit):
    """A vmapped, auto-reset CentipedeFour under the ``fast`` profile (the wrapper tests do not
    depend on the integrator, and Euler compiles several times faster than RK4 on CPU), with
    its reset and step compiled once for both wrapper tests."""
    env = envs.make("CentipedeFour", max_steps=MAX_STEPS, profile="fast")
    benv = envs.Batched(envs.AutoReset(env), "vmap")
    return env, benv, quick_jit(benv.reset), quick_jit(benv.step)


def test_registry():
    names = envs.names()
    for n in (
        "CentipedeFour",
        "CentipedeForty",
        "CpCentipedeSix",
        "CpCentipedeFourteen",
        "SnakeThree",
        "SnakeTen",
    ):
        assert n in names
    with pytest.raises(ValueError, match="known environments: CentipedeFour"):
        envs.make("CentipedeFive")
    with pytest.raises(ValueError, match="physics profile"):
        envs.make("SnakeThree", profile="warp-speed")


@pytest.mark.parametrize(
    "name,obs,act",
    [
        ("CentipedeFour", 97, 10),
        ("CentipedeSix", 139, 16),
        ("CentipedeEight", 181, 22),
        ("SnakeThree", 8, 2),
    ],
)
def test_sizes(name, obs, act):
    env = envs.make(name)
    assert (env.observation_size, env.action_size) == (obs, act)
    assert env.graph.observation_size == obs
    assert isinstance(env.mj_model, mujoco.MjModel)


def test_fast_profile_changes_only_solver_settings():
    fast, faithful = envs.make("SnakeThree", profile="fast"), envs.make("SnakeThree")
    assert fast.mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert faithful.mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert (fast.mj_model.opt.iterations, fast.mj_model.opt.ls_iterations) == (4, 8)
    assert faithful.mj_model.opt.iterations == 100
    assert fast.profile == "fast"


def test_rk4_loop_choice():
    from mujoco import mjx

    from nervenet_jax.envs.integrate import rk4_step, rolled_rk4_problem

    assert envs.make("SnakeThree").physics_step is rk4_step  # the default under RK4
    assert envs.make("SnakeThree", rk4_loop="mjx").physics_step is mjx.step
    assert envs.make("SnakeThree", profile="fast").physics_step is mjx.step  # Euler
    with pytest.raises(ValueError, match="rk4_loop"):
        envs.make("SnakeThree", rk4_loop="unrolled")
    sensed = mujoco.MjModel.from_xml_string(
        '<mujoco><option integrator="RK4"/><worldbody><body><joint name="j" type="hinge"/>'
        '<geom size="0.1"/></body></worldbody><sensor><jointpos joint="j"/></sensor></mujoco>')
    assert "sensors" in rolled_rk4_problem(sensed)
    sensed.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    assert "RK4" in rolled_rk4_problem(sensed)


# A free body with an actuated leg whose tip starts in the floor: what the rolled RK4 loop must
# get right (the rotation correction of a spinning free joint, contacts from the first step,
# actuator lengths) in a model that compiles in seconds, unlike a centipede.
LEGGED_BALL = """
<mujoco>
  <option integrator="RK4" timestep="0.01"/>
  <worldbody>
    <geom type="plane" size="5 5 0.1"/>
    <body pos="0 0 0.22">
      <freejoint/>
      <geom type="sphere" size="0.1"/>
      <body pos="0.12 0 0">
        <joint name="hip" type="hinge" axis="0 1 0" range="-10 60" limited="true"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 -0.2" size="0.04"/>
      </body>
    </body>
  </worldbody>
  <actuator><position joint="hip" kp="30"/></actuator>
</mujoco>
"""


def test_rolled_rk4_matches_mjx_step(quick_jit):
    """The rolled stage loop is the installed MJX's RK4 step: the same state after each physics
    step, from a start with contacts and a spinning free joint."""
    from mujoco import mjx

    from nervenet_jax.envs.integrate import rk4_step, rolled_rk4_problem

    mj = mujoco.MjModel.from_xml_string(LEGGED_BALL)
    assert rolled_rk4_problem(mj) is None
    mjd = mujoco.MjData(mj)
    mjd.qvel[3:6] = (2.0, -3.0, 1.0)  # angular velocity of the free joint
    mujoco.mj_forward(mj, mjd)
    assert mjd.ncon > 0  # the leg's tip starts in the floor
    m = mjx.put_model(mj)
    d = mjx.put_data(mj, mjd).replace(ctrl=jnp.asarray([0.5], jnp.float32))
    ours, theirs = quick_jit(rk4_step), quick_jit(mjx.step)
    a = b = d
    for k in range(5):
        a, b = ours(m, a), theirs(m, b)
        if k == 0:  # one step from the same state: equal to float32 rounding
            np.testing.assert_allclose(np.asarray(a.qpos), np.asarray(b.qpos), atol=1e-6)
        for field in ("qpos", "qvel", "act", "qacc", "qacc_warmstart", "actuator_length"):
            x, y = np.asarray(getattr(a, field)), np.asarray(getattr(b, field))
            scale = max(1.0, float(np.abs(y).max(initial=0.0)))
            np.testing.assert_allclose(x, y, atol=1e-4 * scale, err_msg=f"{field}, step {k}")
        assert float(a.time) == float(b.time)
    assert float(jnp.abs(b.qpos - d.qpos).max()) > 1e-3  # the body moved


def test_reset_state(centipede):
    env, reset, _ = centipede
    s = reset(jax.random.PRNGKey(0))
    assert s.obs.shape == (97,)
    assert not bool(s.done) and int(s.info["steps"]) == 0
    for k in envs.METRIC_KEYS:
        assert k in s.metrics
    qpos0 = env.mj_model.qpos0
    assert np.all(np.abs(np.asarray(s.data.qpos) - qpos0) <= 0.1 + 1e-6)
    s2 = reset(jax.random.PRNGKey(1))
    assert not np.allclose(s.data.qpos, s2.data.qpos)


def test_time_limit_truncates_without_terminating(centipede):
    env, reset, step = centipede
    s = reset(jax.random.PRNGKey(0))
    for _ in range(MAX_STEPS):
        assert not bool(s.done)
        s = step(s, jnp.zeros(env.action_size))
    assert bool(s.truncated) and bool(s.done) and not bool(s.terminated)


def test_falling_terminates(centipede):
    env, reset, step = centipede
    s = reset(jax.random.PRNGKey(0))
    low = s.data.replace(qpos=s.data.qpos.at[2].set(0.2))  # torso far below its band
    s = step(s.replace(data=low), jnp.zeros(env.action_size))
    assert bool(s.terminated) and bool(s.done) and not bool(s.truncated)


def test_nonfinite_state_terminates_and_never_leaks_nan(centipede):
    env, reset, step = centipede
    s = reset(jax.random.PRNGKey(0))
    bad = s.data.replace(qvel=s.data.qvel.at[3].set(jnp.nan))
    s = step(s.replace(data=bad), jnp.ones(env.action_size))
    assert bool(s.terminated)
    assert float(s.metrics["nonfinite"]) == 1.0
    assert np.all(np.isfinite(np.asarray(s.obs))) and np.isfinite(float(s.reward))
    # NaN actions are treated as zero (float32, as the other actions: a weak type would recompile)
    s = step(s, jnp.full(env.action_size, jnp.nan, jnp.float32))
    assert np.all(np.isfinite(np.asarray(s.obs)))


def test_batched_auto_reset_keeps_episode_statistics(batched):
    env, _, reset, step = batched
    s = reset(jax.random.split(jax.random.PRNGKey(0), 3))
    assert s.obs.shape == (3, 97)
    total = np.zeros(3)
    for _ in range(MAX_STEPS):
        s = step(s, jnp.zeros((3, env.action_size)))
        total += np.asarray(s.reward)
    assert np.all(np.asarray(s.done)) and np.all(np.asarray(s.truncated))
    assert np.all(np.asarray(s.info["steps"]) == 0)  # new episodes started
    assert np.all(np.asarray(s.info["episode"]["length"]) == MAX_STEPS)
    np.testing.assert_allclose(np.asarray(s.info["episode"]["return"]), total, rtol=1e-5)
    assert not np.allclose(np.asarray(s.obs), np.asarray(s.info["final_obs"]))
    assert envs.resolve_batch_mode(envs.make("CentipedeForty"), "auto", "cpu") == "map"
    assert envs.resolve_batch_mode(envs.make("SnakeFive"), "auto", "cpu") == "map"  # depth 5
    assert envs.resolve_batch_mode(envs.make("SnakeFour"), "auto", "cpu") == "vmap"  # depth 4
    assert envs.resolve_batch_mode(env, "auto", "cpu") == "vmap"  # CentipedeFour, depth 4
    assert envs.resolve_batch_mode(env, "auto", "gpu") == "vmap"


def test_batched_auto_reset_from_a_pool(batched, quick_jit):
    env, benv, reset, step = batched
    # ``begin(key, 5, 3)`` draws a pool of 3 fresh states and starts 5 envs from it. Here the
    # pool comes from the reset compiled for the test above, cut to the wrapped env's own view
    # (what ``begin``'s pool holds), and the 5 envs start from it as ``begin`` starts them.
    starts, shaped = jax.eval_shape(lambda k: benv.begin(k, 5, 3), jax.random.PRNGKey(0))
    pool = envs.wrappers._inner(reset(jax.random.split(jax.random.PRNGKey(1), 3)))
    assert jax.tree_util.tree_structure(pool) == jax.tree_util.tree_structure(shaped)
    assert pool.obs.shape == shaped.obs.shape == (3, 97) and starts.obs.shape == (5, 97)
    s = quick_jit(benv.start_from)(pool, jax.random.split(jax.random.PRNGKey(2), 5))
    pool_qpos = np.asarray(pool.data.qpos)

    def from_pool(qpos) -> bool:
        return all(np.any(np.all(pool_qpos == q, axis=-1)) for q in np.asarray(qpos))

    assert s.obs.shape == (5, 97) and from_pool(s.data.qpos)
    fresh, no_pool = jax.eval_shape(lambda k: benv.begin(k, 3), jax.random.PRNGKey(0))
    assert no_pool is None and fresh.obs.shape == (3, 97)
    assert np.all(np.asarray(s.info["episode_length"]) == 0)
    actions = jnp.zeros((5, env.action_size))
    s = step(s, actions, pool)
    assert not from_pool(s.data.qpos)  # one step moves every env off its start
    for _ in range(MAX_STEPS - 1):
        s = step(s, actions, pool)
    assert np.all(np.asarray(s.done)) and np.all(np.asarray(s.info["steps"]) == 0)
    assert np.all(np.asarray(s.info["episode"]["length"]) == MAX_STEPS)
    assert from_pool(s.data.qpos)  # the new episodes start from pool entries
    with pytest.raises(ValueError, match="AutoReset"):
        envs.Batched(env, "vmap").step(s, actions, pool)


# -- parity with C MuJoCo and the original reward formula, computed in NumPy ---------------------
def c_step(env, qpos, qvel, action):
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, action
    mujoco.mj_forward(m, d)
    before = _progress(env, m, d)
    for _ in range(env.frame_skip):
        mujoco.mj_step(m, d)
    mujoco.mj_rnePostConstraint(m, d)
    after = _progress(env, m, d)
    forward = (after - before) / env.dt
    if isinstance(env, envs.Centipede):
        n = env.num_legs
        cfrc = np.clip(d.cfrc_ext, -1, 1)
        reward = forward - 2.0 / n * np.sum(action**2) - 2e-3 / n * np.sum(cfrc**2) + 1.0
        obs = np.concatenate([d.qpos[2:], d.qvel, cfrc.ravel()])
    else:
        reward = forward - 3e-4 / env.num_pods * np.sum(action**2)
        obs = np.concatenate([d.qpos[2:], d.qvel])
    return d, reward, obs


def _progress(env, m, d):
    if isinstance(env, envs.Centipede):
        last = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"torso_{env.num_legs // 2 - 1}")
        return d.xpos[last, 0]
    return d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip"), 0]


@pytest.mark.parametrize("name", ["CentipedeFour", "CpCentipedeSix", "SnakeThree"])
def test_parity_with_c_mujoco(name, centipede, quick_jit):
    env = centipede[0] if name == "CentipedeFour" else envs.make(name)
    reset, step = (
        (centipede[1], centipede[2])
        if name == "CentipedeFour"
        else (quick_jit(env.reset), quick_jit(env.step))
    )
    s = reset(jax.random.PRNGKey(3))
    rng = np.random.default_rng(0)
    contact = 0.0
    reward_err = []
    for _ in range(6):
        action = rng.uniform(-1, 1, env.action_size).astype(np.float32)
        d, reward, obs = c_step(
            env, np.asarray(s.data.qpos, np.float64), np.asarray(s.data.qvel, np.float64), action
        )
        s = step(s, jnp.asarray(action))
        # Contacts are solved differently (float32, MJX's solver): positions and rewards agree
        # tightly, velocities and clipped contact forces in the aggregate.
        np.testing.assert_allclose(np.asarray(s.data.qpos), d.qpos, atol=5e-2)
        qvel_err = np.linalg.norm(np.asarray(s.data.qvel) - d.qvel) / np.linalg.norm(d.qvel)
        assert qvel_err < 0.15, qvel_err  # measured up to 0.11 in the first contact steps
        n_state = env.mj_model.nq - 2 + env.mj_model.nv
        np.testing.assert_allclose(
            np.asarray(s.obs)[: env.mj_model.nq - 2], obs[: env.mj_model.nq - 2], atol=5e-2
        )
        assert (
            np.mean(np.abs(np.asarray(s.obs)[n_state:] - obs[n_state:])) < 0.15
            if obs.size > n_state
            else True
        )
        assert abs(float(s.reward) - reward) < 0.03, (float(s.reward), reward)
        reward_err.append(float(s.reward) - reward)
        contact += float(s.metrics["contact_cost"])
    assert abs(np.mean(reward_err)) < 0.005, reward_err
    if name != "SnakeThree":
        assert contact > 0  # cfrc_ext is really computed (rne_postconstraint)


# -- the C MuJoCo backend (envs.host) against the same NumPy reference ---------------------------
@pytest.mark.parametrize("name", ["CentipedeFour", "SnakeThree"])
def test_host_env_matches_numpy_reference(name):
    env = envs.make(name, max_steps=MAX_STEPS)
    sims = envs.host.HostEnv(env, 3, threads=2)
    obs = sims.reset(jax.random.split(jax.random.PRNGKey(1), 3))
    assert obs.shape == (3, env.observation_size) and np.isfinite(obs).all()
    rng = np.random.default_rng(2)
    for _ in range(3):
        qpos = [d.qpos.copy() for d in sims.datas]
        qvel = [d.qvel.copy() for d in sims.datas]
        action = rng.uniform(-1, 1, (3, env.action_size))
        res = sims.step(action, np.array([True, True, False]))
        for i in range(2):
            _, reward, ref_obs = c_step(env, qpos[i], qvel[i], action[i])
            assert abs(float(res.reward[i]) - reward) < 1e-3, (res.reward[i], reward)
            np.testing.assert_allclose(res.obs[i], ref_obs, atol=1e-3)
        np.testing.assert_allclose(sims.datas[2].qpos, qpos[2])  # inactive copies stay put
    sims.close()


def test_host_reset_draws_the_mjx_start_state(centipede):
    env, reset, _ = centipede
    keys = jax.random.split(jax.random.PRNGKey(4), 6)
    host_obs = np.array(envs.host.HostEnv(env, 6, threads=1).reset(keys))
    mjx_obs = np.stack([np.asarray(reset(k).obs) for k in keys])
    # obs[1:5] is the root's quaternion: MJX's forward pass hands it back normalised, C MuJoCo
    # (and so the original) keeps the drawn one until the first step integrates it.
    for obs in (host_obs, mjx_obs):
        obs[:, 1:5] /= np.linalg.norm(obs[:, 1:5], axis=1, keepdims=True)
    n = env.mj_model.nq - 2  # positions tightly; velocities and contact forces to float32
    np.testing.assert_allclose(host_obs[:, :n], mjx_obs[:, :n], atol=1e-5)
    np.testing.assert_allclose(host_obs, mjx_obs, atol=2e-2)
