"""Brax's PPO beside this project's trainer on the same MJX body, in one process on one card.

    python experiments/vs_brax.py --env CentipedeSix --profile fast --num-envs 4096 \
        --steps 5e6 --out benchmarks/results/vs_brax

The env is this project's (``envs.make``: the same model, profile, reward and reset), wrapped
as a ``brax.envs.Env``; Brax's ``ppo.train`` trains its MLP (64-64 tanh policy and value, as
this project's) with the same batch: ``num_envs`` envs, ``unroll_length`` steps each per
update, ``num_minibatches`` minibatches, ``update_epochs`` passes. Then this project's MLP and
NerveNet train the same number of env steps. Each record holds the env steps/s of both
(Brax's own ``training/sps`` of its last epoch, and ours after compile), the
compile and wall times (Brax trains in two epochs of half the steps each, so its second epoch's
``training/sps`` is free of its compile), and the reward reached: the mean return of ``--eval-envs``
deterministic episodes of each final policy on the same MJX env.

Brax 0.14.2's ``ppo.train`` calls ``jax.device_put_replicated``, which jax 0.10 and later no
longer have, and under jax 0.10's ``jax.pmap`` its training epochs ran about 200 times slower
(CPU, jax 0.10.2, SnakeThree at 8 envs: 55 against 11,000 env steps/s): ``shim_brax`` puts
back the first and runs Brax's ``pmap`` calls as ``jit(vmap)`` over the one device
(``brax_shim`` in the record says so). The episode limit is Brax's ``EpisodeWrapper`` for
Brax (the env's own limit is set past it), the env's ``max_steps`` for ours; both are
``--episode-length``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from nervenet_jax import TrainConfig, envs
from nervenet_jax.bench import device_name
from nervenet_jax.driver import run_training
from nervenet_jax.evaluate import Policy, evaluate

OUT = Path("benchmarks/results/vs_brax")


def shim_brax() -> str:
    """Make Brax 0.14.2's ``ppo.train`` run on one device under jax 0.10+: put back
    ``jax.device_put_replicated`` (one stacked copy per device) and run its ``jax.pmap`` calls
    as ``jax.jit(jax.vmap(...))`` over the axis of one device (the same collectives, named
    axis and donation)."""
    notes = []
    if not hasattr(jax, "device_put_replicated"):
        def device_put_replicated(x, devices):
            return jax.tree_util.tree_map(lambda a: jnp.stack([jnp.asarray(a)] * len(devices)),
                                          x)

        jax.device_put_replicated = device_put_replicated
        notes.append("jax.device_put_replicated = one stacked copy per device")
    if jax.local_device_count() != 1:
        raise SystemExit("vs_brax.py times one card: make one visible (CUDA_VISIBLE_DEVICES)")

    def pmap(fn, axis_name=None, in_axes=0, donate_argnums=(), **unused):
        return jax.jit(jax.vmap(fn, in_axes=in_axes, axis_name=axis_name),
                       donate_argnums=donate_argnums)

    jax.pmap = pmap
    notes.append("jax.pmap = jax.jit(jax.vmap(fn, axis_name)) over one device")
    return "; ".join(notes)


def brax_env(env: envs.MjxEnv):
    """``env`` as a ``brax.envs.Env``: ``done`` is the env's termination, Brax's wrappers add
    the time limit and the auto-reset."""
    from brax.envs.base import Env, State

    class Wrapped(Env):
        def reset(self, rng: jax.Array) -> State:
            s = env.reset(rng)
            return State(pipeline_state=s, obs=s.obs, reward=s.reward,
                         done=s.terminated.astype(jnp.float32), metrics={}, info={})

        def step(self, state: State, action: jax.Array) -> State:
            s = env.step(state.pipeline_state, action)
            return state.replace(pipeline_state=s, obs=s.obs, reward=s.reward,
                                 done=s.terminated.astype(jnp.float32))

        @property
        def observation_size(self) -> int:
            return env.observation_size

        @property
        def action_size(self) -> int:
            return env.action_size

        @property
        def backend(self) -> str:
            return "mjx"

    return Wrapped()


def run_brax(env: envs.MjxEnv, args: argparse.Namespace, steps: int) -> dict:
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    marks: list[tuple[float, dict]] = []
    t0 = time.perf_counter()
    factory = lambda obs, act, preprocess_observations_fn: ppo_networks.make_ppo_networks(  # noqa: E731
        obs, act, preprocess_observations_fn=preprocess_observations_fn,
        policy_hidden_layer_sizes=(64, 64), value_hidden_layer_sizes=(64, 64),
        activation=jax.nn.tanh)
    make_policy, params, _ = ppo.train(
        brax_env(env), num_timesteps=steps, episode_length=args.episode_length,
        num_envs=args.num_envs, unroll_length=args.unroll_length,
        batch_size=args.num_envs // args.num_minibatches, num_minibatches=args.num_minibatches,
        num_updates_per_batch=args.update_epochs, learning_rate=3e-4, entropy_cost=0.0,
        discounting=0.99, gae_lambda=0.95, clipping_epsilon=0.2, normalize_observations=True,
        max_grad_norm=0.5, num_evals=3, num_eval_envs=args.eval_envs, deterministic_eval=True,
        network_factory=factory, seed=args.seed, use_pmap_on_reset=False,
        progress_fn=lambda step, metrics: marks.append((time.perf_counter(), dict(metrics))))
    wall = time.perf_counter() - t0
    last = marks[-1][1]
    sps = last.get("training/sps")
    return {"brax_env_steps_per_s": float(sps) if sps is not None else None,
            "brax_wall_s": wall,
            "brax_reward": float(last.get("eval/episode_reward", np.nan)),
            "brax_first_eval_s": marks[0][0] - t0}


def run_ours(env_name: str, model: str, args: argparse.Namespace, steps: int) -> dict:
    cfg = TrainConfig.from_flat(env=env_name, model=model, profile=args.profile,
                                num_envs=args.num_envs, unroll_length=args.unroll_length,
                                num_minibatches=args.num_minibatches,
                                update_epochs=args.update_epochs, total_steps=steps,
                                max_episode_steps=args.episode_length, seeds=(args.seed,),
                                reset_pool=args.reset_pool)
    res = run_training(cfg, iterations_per_call=args.iterations_per_call)
    final = res["seeds"][args.seed]
    env = envs.make(env_name, profile=args.profile, max_steps=args.episode_length)
    from nervenet_jax import factory, graph

    net = factory.network(cfg, graph.pad(env.graph))
    policy = Policy(env, net, final["params"], final["obs_stats"], cfg.network.obs_clip, model)
    ev = evaluate(policy, args.eval_envs, deterministic=True, backend="mjx")
    spent = cfg.num_iterations * cfg.steps_per_iteration
    return {"train_env_steps_per_s": spent / res["wall_s"], "compile_s": res["compile_s"],
            "wall_s": res["wall_s"], "reward": ev["reward_mean"]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="CentipedeSix")
    p.add_argument("--profile", default="fast")
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--unroll-length", type=int, default=32)
    p.add_argument("--num-minibatches", type=int, default=4)
    p.add_argument("--update-epochs", type=int, default=4)
    p.add_argument("--steps", type=float, default=5e6)
    p.add_argument("--episode-length", type=int, default=1000)
    p.add_argument("--eval-envs", type=int, default=128)
    p.add_argument("--reset-pool", type=int, default=0,
                   help="this project's runs restart finished episodes from a pool of this "
                   "many initial states (-1: num_envs of them, nothing sampled in the step, "
                   "as Brax's auto-reset restarts each env from its own first state; 0: "
                   "freshly sampled states)")
    p.add_argument("--iterations-per-call", type=int, default=10)
    p.add_argument("--models", default="brax,mlp,nervenet",
                   help="brax (its MLP) and this project's models, in that order")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    steps = int(args.steps)
    if args.reset_pool < 0:
        args.reset_pool = args.num_envs
    shim = shim_brax()
    rec = {"device": device_name(), "env": args.env, "profile": args.profile,
           "num_envs": args.num_envs, "unroll_length": args.unroll_length,
           "num_minibatches": args.num_minibatches, "update_epochs": args.update_epochs,
           "env_steps": steps, "seed": args.seed, "eval_episodes": args.eval_envs,
           "reset_pool": args.reset_pool,
           "brax_shim": shim, "jax": jax.__version__}
    try:
        import importlib.metadata as meta

        rec["brax"] = meta.version("brax")
        rec["mujoco_mjx"] = meta.version("mujoco-mjx")
    except Exception:  # noqa: BLE001 - versions are informative only
        pass
    models = [m for m in args.models.split(",") if m]
    args.out.mkdir(parents=True, exist_ok=True)
    slug = rec["device"].lower().replace(" ", "-").replace("(", "").replace(")", "")
    path = args.out / f"{slug}_{args.env}_{args.profile}_n{args.num_envs}.json"
    if "brax" in models:
        # Brax's wrappers end the episodes; the env's own limit lies past them
        env = envs.make(args.env, profile=args.profile, max_steps=args.episode_length + 1)
        rec.update(run_brax(env, args, steps))
        print(f"brax: {rec['brax_env_steps_per_s']} env steps/s, reward {rec['brax_reward']:.1f}",
              file=sys.stderr, flush=True)
        path.write_text(json.dumps(rec, indent=1))  # each model's numbers kept as they come
    for model in (m for m in models if m != "brax"):
        ours = run_ours(args.env, model, args, steps)
        rec[model] = ours
        print(f"{model}: {ours['train_env_steps_per_s']:.0f} env steps/s, reward "
              f"{ours['reward']:.1f}", file=sys.stderr, flush=True)
        path.write_text(json.dumps(rec, indent=1))
    if "mlp" in rec:  # the like-for-like pair: Brax's MLP and this project's
        rec["model"] = "mlp"
        rec["train_env_steps_per_s"] = rec["mlp"]["train_env_steps_per_s"]
        if rec.get("brax_env_steps_per_s"):
            rec["mlp_over_brax"] = rec["train_env_steps_per_s"] / rec["brax_env_steps_per_s"]
    path.write_text(json.dumps(rec, indent=1))
    print(json.dumps(rec, indent=1))


if __name__ == "__main__":
    main()
