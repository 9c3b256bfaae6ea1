"""Figure 5.1's tasks step as Gymnasium's v5 envs do: from the same state and actions, the same
observations, rewards and terminations (C MuJoCo, the evaluation path; the MJX env shares its
task hooks, held to C MuJoCo by the other env tests and checked here on one task)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nervenet_jax import envs

gym = pytest.importorskip("gymnasium")
TASKS = ["HalfCheetah", "Hopper", "Walker2d", "Swimmer", "Ant", "InvertedPendulum", "Reacher",
         "InvertedDoublePendulum", "InvertedPendulumPaper"]


@pytest.mark.parametrize("name", TASKS)
def test_a_task_steps_as_gymnasium_v5(name):
    ours = envs.make(name)
    paper = name == "InvertedPendulumPaper"  # v5's task less the paper's two penalties
    theirs = gym.make(f"{name.removesuffix('Paper')}-v5").unwrapped
    obs0, _ = theirs.reset(seed=3)
    host = envs.host.HostEnv(ours, 1, threads=1)
    rng = np.random.default_rng(0)
    try:
        host.reset(jax.random.PRNGKey(0)[None])
        qpos, qvel = theirs.data.qpos.copy(), theirs.data.qvel.copy()
        host._place(np.arange(1), qpos[None], qvel[None])
        start = host._start(host._gather())
        host.x = np.asarray(start[1])
        np.testing.assert_allclose(np.asarray(start[0])[0], obs0, rtol=1e-4, atol=1e-4)
        low, high = ours.ctrl_low, ours.ctrl_high
        costs = []
        for t in range(25):
            action = rng.uniform(-1, 1, ours.action_size).astype(np.float32)
            ctrl = low + (action + 1) * 0.5 * (high - low)
            obs, reward, terminated, _, _ = theirs.step(ctrl)
            res = host.step(action[None])
            if paper:
                cost = 0.01 * theirs.data.qpos[0] ** 2 + 1e-3 * theirs.data.qvel[1] ** 2
                costs.append(cost)
                assert abs(float(res.reward[0]) - (reward - cost)) < 1e-6, t
                reward -= cost
            np.testing.assert_allclose(res.obs[0], obs, rtol=1e-3, atol=1e-3, err_msg=f"t={t}")
            assert abs(float(res.reward[0]) - reward) < 1e-3 * max(1.0, abs(reward)), t
            assert bool(res.terminated[0]) == terminated, t
            if terminated:
                break
        assert not paper or max(costs) > 1e-5  # the penalties are there to be seen
    finally:
        host.close()
        theirs.close()


def test_the_tasks_are_registered_with_their_sizes():
    sizes = {n: (envs.make(n).observation_size, envs.make(n).action_size) for n in TASKS}
    assert sizes == {"HalfCheetah": (17, 6), "Hopper": (11, 3), "Walker2d": (17, 6),
                     "Swimmer": (8, 2), "Ant": (105, 8), "InvertedPendulum": (4, 1),
                     "Reacher": (10, 2), "InvertedDoublePendulum": (9, 1),
                     "InvertedPendulumPaper": (4, 1)}
    for n in TASKS:
        g = envs.agent_graph(n)
        assert g.observation_size == sizes[n][0] and g.action_size == sizes[n][1]
        covered = np.concatenate([o for o in g.node_obs if o.size])
        assert covered.max() < sizes[n][0]
        if n in ("Reacher", "InvertedDoublePendulum"):  # every entry lands on one node
            assert sorted(covered.tolist()) == list(range(sizes[n][0]))
    assert set(TASKS) <= set(envs.names()) and envs.family("Ant") == "Gym"


@pytest.mark.parametrize("name,key,push", [("Hopper", 1, 0.3), ("Reacher", 2, 0.4),
                                            ("InvertedDoublePendulum", 2, 0.4)])
def test_the_mjx_env_of_a_task_steps_as_c_mujoco(name, key, push, quick_jit):
    """On MJX, the same observation and reward as C MuJoCo after a step from the same state
    (Reacher and InvertedDoublePendulum: observations that are not per-joint slices)."""
    env = envs.make(name, profile="fast")
    state = quick_jit(env.reset)(jax.random.PRNGKey(key))
    action = jnp.full((env.action_size,), push)
    nxt = quick_jit(env.step)(state, action)
    host = envs.host.HostEnv(env, 1, threads=1)
    try:
        host.reset(jax.random.PRNGKey(0)[None])
        host._place(np.arange(1), np.asarray(state.data.qpos)[None],
                    np.asarray(state.data.qvel)[None])
        host.x = np.asarray(host._start(host._gather())[1])
        res = host.step(np.asarray(action)[None])
    finally:
        host.close()
    np.testing.assert_allclose(res.obs[0], nxt.obs, rtol=1e-3, atol=1e-3)
    assert abs(float(res.reward[0]) - float(nxt.reward)) < 1e-3


def test_reacher_goals_lie_in_the_disc_and_episodes_last_50_steps():
    env = envs.make("Reacher", profile="fast")
    goals = jax.vmap(env.sample_initial)(jax.random.split(jax.random.PRNGKey(0), 256))[0]
    radius = np.linalg.norm(np.asarray(goals[:, -2:]), axis=1)
    assert radius.max() < 0.2 and radius.min() >= 0.0 and np.median(radius) > 0.1
    assert env.max_steps == 50
