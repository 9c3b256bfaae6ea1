"""``envs.make(name, physics_impl="warp")``: MuJoCo Warp's kernels, called from the XLA
program, step a single environment of each family as MJX's JAX implementation does (contact
forces included). Run where warp-lang is installed (a GPU machine, or a CPU one: Warp compiles
its kernels for the CPU too); batches of Warp environments are refused in one line."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nervenet_jax import envs

needs_warp = pytest.mark.skipif(not envs.warp_installed(), reason="warp-lang is not installed")


def test_an_unknown_implementation_is_refused():
    with pytest.raises(ValueError, match="unknown physics implementation"):
        envs.make("SnakeThree", physics_impl="cuda")


@needs_warp
@pytest.mark.parametrize("name,profile", [("CentipedeFour", "faithful"), ("SnakeThree", "faithful"),
                                          ("WalkerHopper", "fast"), ("Ant", "fast")])
def test_warp_steps_as_the_jax_implementation(name, profile):
    """From the same reset, three steps under the same random actions (before two solvers'
    contact answers part the trajectories): positions, rewards and observations (contact
    forces among them) agree with MJX's JAX step."""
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
def test_a_batch_of_warp_environments_is_refused():
    env = envs.make("SnakeThree", physics_impl="warp")
    with pytest.raises(ValueError, match="contact buffers"):
        envs.Batched(envs.AutoReset(env), "vmap")
    with pytest.raises(ValueError, match="physics_impl 'jax'"):
        envs.make("SnakeThree", physics_impl="warp", randomize="mass=0.8:1.2")
