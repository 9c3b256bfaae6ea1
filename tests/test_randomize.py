"""Training under domain randomisation: scales drawn per environment at every reset, fixed
within an episode, acting on the MJX physics as a perturbed body's do."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nervenet_jax import envs
from nervenet_jax.cli import main
from nervenet_jax.config import TrainConfig

RANGES = "mass=0.5:2,gear=0.5:2,friction=0.5:1.5"


@pytest.fixture(scope="module")
def rollout(quick_jit):
    """8 randomised SnakeThree envs reset from a pool of 2 and stepped 30 times (episodes of
    10 steps), and the scales of every env at every step."""
    env = envs.make("SnakeThree", profile="fast", max_steps=10, randomize=RANGES)
    batched = envs.Batched(envs.AutoReset(env), "vmap")

    def run(key):
        state, pool = batched.begin(key, 8, 2)

        def step(s, k):
            action = jax.random.uniform(k, (8, env.action_size), minval=-1, maxval=1)
            nxt = batched.step(s, action, pool)
            return nxt, (nxt.info["physics"], nxt.done)

        first = state.info["physics"]
        _, (physics, done) = jax.lax.scan(step, state, jax.random.split(key, 30))
        return first, physics, done

    return quick_jit(run)(jax.random.PRNGKey(0))


def test_scales_differ_across_a_batch_and_hold_within_an_episode(rollout):
    first, physics, done = rollout
    lo_hi = {"mass": (0.5, 2), "gear": (0.5, 2), "friction": (0.5, 1.5)}
    for name, (lo, hi) in lo_hi.items():
        x = np.asarray(physics[name])  # (steps, envs)
        assert ((x >= lo) & (x <= hi)).all()
        assert len(np.unique(np.asarray(first[name]))) == 8  # not the pool's two draws
        d = np.asarray(done)
        prev = np.concatenate([np.asarray(first[name])[None], x[:-1]])
        assert (x[~d] == prev[~d]).all()  # no change within an episode
        assert (x[d] != prev[d]).all()  # a new draw at every restart


def test_a_drawn_scale_steps_as_the_perturbed_body(quick_jit):
    """The randomised env with scales s steps exactly as ``envs.make(perturb=s)``."""
    rand = envs.make("SnakeThree", profile="fast", randomize=RANGES)
    state = rand.reset(jax.random.PRNGKey(3))
    scales = {k: float(v) for k, v in state.info["physics"].items()}
    fixed = envs.make("SnakeThree", profile="fast", perturb=scales)
    action = jnp.full((rand.action_size,), 0.7)
    step = quick_jit(rand.step)
    a = step(state, action)
    plain = state.replace(info={k: v for k, v in state.info.items() if k != "physics"})
    b = quick_jit(fixed.step)(plain, action)
    np.testing.assert_allclose(a.data.qpos, b.data.qpos, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(a.reward, b.reward, rtol=1e-5, atol=1e-6)
    # scales of one: the nominal body, by the same program
    ones = {k: jnp.ones_like(v) for k, v in state.info["physics"].items()}
    nominal = step(state.replace(info=dict(state.info, physics=ones)), action)
    assert not np.allclose(a.data.qpos, nominal.data.qpos)  # the scales reached the physics


def test_the_config_records_the_ranges():
    cfg = TrainConfig.from_flat(env="SnakeThree", randomize="mass=0.75:1.25").validate()
    assert TrainConfig.from_dict(cfg.to_dict()).env.randomize == "mass=0.75:1.25"
    assert envs.parse_randomize(cfg.env.randomize).mass == (0.75, 1.25)


@pytest.mark.parametrize("spec,message", [
    ("mass=1.2:0.8", "empty or inverted"), ("mass=1:1", "empty or inverted"),
    ("colour=0.5:1", "unknown field"), ("gear=-1:2", "above 0"), ("mass=0.5", "FIELD=LOW:HIGH"),
    ("mass=0.5:1,mass=1:2", "twice"),
])
def test_bad_ranges_exit_2_with_one_line(spec, message, capsys):
    assert main(["train", "--env", "SnakeThree", "--randomize", spec]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "--randomize" in err
