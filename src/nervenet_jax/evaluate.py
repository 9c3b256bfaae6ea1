"""Evaluating checkpoints, on their own agent or zero-shot on another of the same family."""

from __future__ import annotations

import argparse
import json
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nervenet_jax import envs, factory, models
from nervenet_jax import graph as graph_lib
from nervenet_jax.checkpoint import Checkpoint
from nervenet_jax.checkpoint import load as load_checkpoint
from nervenet_jax.envs import host
from nervenet_jax.flags import add_backend_flag, number
from nervenet_jax.models import Network
from nervenet_jax.ppo import RunningStats, normalize


class Policy(NamedTuple):
    """A network, its parameters and observation normaliser, ready for one environment."""

    env: envs.MjxEnv
    network: Network
    params: Any
    obs_stats: RunningStats | None
    obs_clip: float
    model: str


def random_policy(env_name: str, profile: str = "faithful", max_steps: int = 1000) -> Policy:
    """The uniform-random baseline on ``env_name``."""
    env = envs.make(env_name, profile=profile, max_steps=max_steps)
    padded = graph_lib.pad(env.graph)
    net = models.make_network("random", padded, None)
    return Policy(env, net, net.init(jax.random.PRNGKey(0)), None, 5.0, "random")


def policy_for(ckpt: Checkpoint, env_name: str | None = None, transfer: str | None = None,
               profile: str | None = None, max_steps: int = 1000,
               perturb: envs.Perturb | dict | None = None) -> Policy:
    """The checkpoint's policy on ``env_name`` (default: its own env), transferred if needed.

    NerveNet and TreeNet reuse their weights on any agent of the family (new nodes reuse the
    weights of their kind); an MLP on another agent needs ``transfer='mlpaa'`` or ``'mlpp'``.
    ``perturb`` scales the target body's mass, gears or friction (``envs.Perturb``).
    """
    cfg, model = ckpt.config, ckpt.config.network.model
    own = cfg.env.name
    profile = profile or cfg.env.profile
    if cfg.env.multi:
        return _several_bodies_policy(ckpt, env_name, transfer, profile, max_steps, perturb)
    env_name = env_name or own
    src_graph = factory.agent_graph(own, model)
    src_padded = graph_lib.pad(src_graph)
    env = envs.make(env_name, profile=profile, max_steps=max_steps, perturb=perturb,
                    task=cfg.env.task if envs.is_mjcf_path(env_name) else "")
    clip = cfg.network.obs_clip
    if env_name == own:
        return Policy(env, factory.network(cfg, src_padded), ckpt.params, ckpt.obs_stats, clip,
                      model)
    families = {envs.family(n).replace("Cp", "") for n in (env_name, own)}
    mjcf = "Mjcf" in families and model != "mlp"  # graph models: the node kinds decide
    if len(families) > 1 and not mjcf:
        raise ValueError(f"a {own} checkpoint cannot drive {env_name}: transfer works "
                         "within one family of agents (Centipede/CpCentipede, or Snake), or "
                         "for NerveNet and TreeNet onto an MJCF body of node kinds it knows")
    if model == "mlp" and transfer is None:
        raise ValueError(f"an MLP checkpoint trained on {own} cannot run {env_name} as it is "
                         "(different observation and action sizes): pass --transfer mlpaa or "
                         "--transfer mlpp")
    dst_graph = factory.agent_graph(env_name, model)
    net = factory.network(cfg, graph_lib.pad(dst_graph, kinds=src_padded.kinds))
    template = net.init(jax.random.PRNGKey(1))
    params = models.transfer_params(model, ckpt.params, template, src_graph, dst_graph,
                                    transfer or "mlpaa")
    stats = transfer_obs_stats(ckpt.obs_stats, src_graph, dst_graph)
    return Policy(env, net, params, stats, clip, model)


def _several_bodies_policy(ckpt: Checkpoint, env_name: str | None, transfer: str | None,
                           profile: str, max_steps: int,
                           perturb: envs.Perturb | dict | None) -> Policy:
    """A checkpoint of several bodies on one of them (its network for that body alone, exact),
    or zero-shot on another body whose node kinds it knows (NerveNet, TreeNet)."""
    cfg, model = ckpt.config, ckpt.config.network.model
    bodies = cfg.env.names
    if not env_name or env_name == cfg.env.name:
        raise ValueError(f"the checkpoint drives {len(bodies)} bodies ({', '.join(bodies)}); "
                         "name one with --env")
    if transfer is not None:
        raise ValueError("--transfer remaps an MLP trained on one body; a checkpoint of "
                         "several bodies runs its own bodies as they are, and others zero-shot "
                         "with nervenet or treenet")
    graphs = factory.agent_graphs(cfg)
    kinds = factory.padded_graph(cfg, graphs).kinds

    def body(b: int) -> tuple[Any, RunningStats]:
        """Body ``b``'s parameters and normaliser, cut to its own sizes."""
        net = factory.network(cfg, graph_lib.pad(graphs[b], kinds=kinds))
        params = (models.body_params(ckpt.params, b) if model in models.MULTITASK_MLPS
                  else ckpt.params)
        params = models.pad_params(params, net.init(jax.random.PRNGKey(1)))
        size = graphs[b].observation_size
        stats = jax.tree_util.tree_map(lambda x: x[b], ckpt.obs_stats)
        return params, RunningStats(stats.mean[:size], stats.var[:size], stats.count)

    env = envs.make(env_name, profile=profile, max_steps=max_steps, perturb=perturb)
    clip = cfg.network.obs_clip
    if env_name in bodies:
        b = bodies.index(env_name)
        net = factory.network(cfg, graph_lib.pad(graphs[b], kinds=kinds))
        return Policy(env, net, *body(b), clip, model)
    if model not in models.GRAPH_MODELS:
        raise ValueError(f"a {model} checkpoint has layers per body: it drives only its own "
                         f"bodies ({', '.join(bodies)}); zero-shot needs nervenet or treenet")
    dst = factory.agent_graph(env_name, model)
    net = factory.network(cfg, graph_lib.pad(dst, kinds=kinds))  # new kinds: ValueError
    # the source body: the one sharing most node kinds with the target (the first on ties)
    b = max(range(len(bodies)), key=lambda i: (len(set(graphs[i].node_kinds)
                                                   & set(dst.node_kinds)), -i))
    params, stats = body(b)
    params = models.transfer_params(model, params, net.init(jax.random.PRNGKey(1)), graphs[b],
                                    dst)
    return Policy(env, net, params, transfer_obs_stats(stats, graphs[b], dst), clip, model)


def transfer_obs_stats(stats: RunningStats, src: graph_lib.AgentGraph,
                       dst: graph_lib.AgentGraph) -> RunningStats:
    """The observation normaliser of ``src`` laid out for ``dst``.

    Entries of same-named nodes are copied; entries of nodes new to ``dst`` get the pooled
    mean and variance of that slot over the ``src`` nodes of the same kind (the nodes whose
    weights they reuse), so their inputs are scaled as in training; the rest get 0 / 1.
    """
    src_idx = models.transfer.observation_sources(src, dst)
    valid = jnp.asarray(src_idx >= 0)
    idx = np.where(src_idx >= 0, src_idx, 0)
    n = jnp.maximum(valid.sum(axis=1), 1)
    mean_k, var_k = stats.mean[idx], stats.var[idx]
    mean = jnp.where(valid, mean_k, 0.0).sum(axis=1) / n
    # within-node variance plus the spread of the node means: exact for a single source
    spread = jnp.where(valid, var_k + (mean_k - mean[:, None]) ** 2, 0.0).sum(axis=1) / n
    any_valid = valid.any(axis=1)
    return RunningStats(jnp.where(any_valid, mean, 0.0), jnp.where(any_valid, spread, 1.0),
                        stats.count)


def make_actor(policy: Policy, deterministic: bool = False):
    """``act(params, obs_stats, obs, key) -> action`` for a batch of raw observations."""
    net, n_act = policy.network, policy.env.action_size

    def act(params, stats, obs, key):
        if stats is not None:
            obs = normalize(stats, obs, policy.obs_clip)
        mean, log_std, _ = net.apply(params, obs)
        mean, log_std = mean[..., :n_act], log_std[..., :n_act]
        if net.uniform:
            return jax.random.uniform(key, mean.shape, minval=-1.0, maxval=1.0)
        if deterministic:
            return mean
        return mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)

    return act


def make_rollout(policy: Policy, episodes: int, deterministic: bool = False,
                 batch_mode: str = "auto"):
    """A jitted ``run(key, params, obs_stats) -> per-episode (return, length, distance)``.

    Runs ``episodes`` environments side by side until each one's first episode ends.
    """
    env = policy.env
    batched = envs.Batched(env, batch_mode)
    act = make_actor(policy, deterministic)

    def run(key, params, stats):
        k_reset, k_run = jax.random.split(key)
        state = batched.reset(jax.random.split(k_reset, episodes))
        zeros = jnp.zeros(episodes)
        carry0 = (state, k_run, jnp.ones(episodes, bool), zeros, zeros, zeros, jnp.int32(0))

        def cond(c):
            return jnp.any(c[2]) & (c[6] < env.max_steps)

        def body(c):
            state, key, alive, ret, length, dist, t = c
            key, sub = jax.random.split(key)
            nxt = batched.step(state, act(params, stats, state.obs, sub))
            ret = ret + jnp.where(alive, nxt.reward, 0.0)
            length = length + alive
            dist = jnp.where(alive, nxt.metrics["distance"], dist)
            return nxt, key, alive & ~nxt.done, ret, length, dist, t + 1

        _, _, _, ret, length, dist, _ = jax.lax.while_loop(cond, body, carry0)
        return ret, length, dist

    return jax.jit(run)


def rollout_mujoco(policy: Policy, episodes: int, deterministic: bool = False, seed: int = 0,
                   threads: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-episode (return, length, distance) with C MuJoCo physics (``envs.host.HostEnv``).

    The physics is the env's own model and profile (``faithful``: exactly the original's);
    the policy runs jitted on the whole batch once per env step.
    """
    env = policy.env
    sims = host.HostEnv(env, episodes, threads)
    act = jax.jit(make_actor(policy, deterministic))
    try:
        k_reset, key = jax.random.split(jax.random.PRNGKey(seed))
        obs = sims.reset(jax.random.split(k_reset, episodes))
        x0 = sims.x.copy()
        alive = np.ones(episodes, bool)
        ret, length = np.zeros(episodes), np.zeros(episodes)
        dist = np.zeros(episodes)
        for _ in range(env.max_steps):
            if not alive.any():
                break
            key, sub = jax.random.split(key)
            action = np.asarray(act(policy.params, policy.obs_stats, jnp.asarray(obs), sub))
            res = sims.step(action, alive)
            ret += np.where(alive, res.reward, 0.0)
            length += alive
            dist = np.where(alive, res.x_position - x0, dist)
            obs = res.obs
            alive &= ~res.terminated
    finally:
        sims.close()
    return ret, length, dist


def summarize(ret: np.ndarray, length: np.ndarray, dist: np.ndarray) -> dict[str, float]:
    ret, length, dist = (np.asarray(x, np.float64) for x in (ret, length, dist))
    return {"reward_mean": float(ret.mean()), "reward_std": float(ret.std()),
            "reward_max": float(ret.max()), "length_mean": float(length.mean()),
            "distance_mean": float(dist.mean()), "distance_std": float(dist.std()),
            "episodes": int(ret.shape[0])}


BACKENDS = ("auto", "mujoco", "mjx")


def resolve_backend(backend: str) -> str:
    """``auto``: C MuJoCo on the host, on every machine (the original's own physics).

    Measured (docs/benchmarks.md): 100 ``faithful`` episodes of CentipedeForty take 24.8 s on an
    H100 machine's 16 host cores and 56 s on a 2-core CPU, while MJX on the H100 had not finished
    compiling its RK4 program after 535 s; MJX pays a compile per target and policy, which only
    thousands of episodes repay. Pass ``'mjx'`` for one XLA program on the accelerator.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown evaluation backend {backend!r}; choose one of "
                         f"{list(BACKENDS)}")
    return "mujoco" if backend == "auto" else backend


def evaluate(policy: Policy, episodes: int = 100, deterministic: bool = False, seed: int = 0,
             batch_mode: str = "auto", backend: str = "auto",
             threads: int | None = None) -> dict[str, float]:
    """Average, std and max episode reward, running length and distance over ``episodes``.

    ``backend='mjx'`` runs the whole evaluation as one XLA program on the accelerator (its
    compile repays only for thousands of episodes);
    ``'mujoco'`` steps C MuJoCo on the host in ``threads`` threads; ``'auto'`` is ``'mujoco'``
    (``resolve_backend`` says why).
    """
    if episodes <= 0:
        raise ValueError(f"episodes must be positive, got {episodes}")
    backend = resolve_backend(backend)
    if backend == "mjx":
        run = make_rollout(policy, episodes, deterministic, batch_mode)
        ret, length, dist = run(jax.random.PRNGKey(seed), policy.params, policy.obs_stats)
    else:
        ret, length, dist = rollout_mujoco(policy, episodes, deterministic, seed, threads)
    out = summarize(np.asarray(ret), np.asarray(length), np.asarray(dist))
    out.update(env=policy.env.name, model=policy.model, profile=policy.env.profile,
               deterministic=deterministic, backend=backend)
    return out


# -- the evaluate command ---------------------------------------------------------------------

def cmd_evaluate(args: argparse.Namespace) -> int:
    if args.checkpoint == "random":
        if not args.env:
            raise ValueError("evaluating the random policy needs --env NAME")
        policy = random_policy(args.env, args.profile or "faithful", args.max_steps)
    else:
        ckpt = load_checkpoint(args.checkpoint, xml=args.xml)
        if ckpt.config.env.multi and not args.env:  # every body of a several-body checkpoint
            results = {name: evaluate(
                policy_for(ckpt, name, args.transfer, args.profile or "faithful",
                                    args.max_steps),
                args.episodes, args.deterministic, args.seed, backend=args.backend)
                for name in ckpt.config.env.names}
            if args.json:
                print(json.dumps({"bodies": results, "reward_mean": float(
                    sum(r["reward_mean"] for r in results.values()) / len(results))}))
            else:
                for result in results.values():
                    _print_result(result, args.deterministic)
            return 0
        policy = policy_for(ckpt, args.env, args.transfer, args.profile or "faithful",
                                     args.max_steps)
    result = evaluate(policy, args.episodes, args.deterministic, args.seed,
                               backend=args.backend)
    if args.json:
        print(json.dumps(result))
    else:
        _print_result(result, args.deterministic)
    return 0


def _print_result(result: dict, deterministic: bool) -> None:
    print(f"{result['model']} on {result['env']} ({result['profile']} physics on "
          f"{result['backend']}, "
          f"{result['episodes']} episodes{', deterministic' if deterministic else ''})")
    print(f"  reward   mean {result['reward_mean']:.1f}  std {result['reward_std']:.1f}  "
          f"max {result['reward_max']:.1f}")
    print(f"  distance mean {result['distance_mean']:.2f}  std {result['distance_std']:.2f}"
          f"   length mean {result['length_mean']:.1f} steps")


def add_command(sub: argparse._SubParsersAction) -> None:
    """``nervenet-jax evaluate`` on the sub-command parser."""
    e = sub.add_parser("evaluate", help="evaluate a checkpoint (or 'random') on an env")
    e.add_argument("checkpoint", help="run directory, checkpoint directory or file, or 'random'")
    e.add_argument("--env", help="environment (default: the one it was trained on)")
    e.add_argument("--xml", metavar="PATH", help="the MJCF file of a checkpoint trained with "
                   "--xml, where it now lies (it must be the same file)")
    e.add_argument("--episodes", type=number, default=100)
    e.add_argument("--deterministic", action="store_true", help="act with the policy mean")
    e.add_argument("--transfer", choices=["mlpaa", "mlpp"], help="MLP weight transfer scheme")
    e.add_argument("--profile", choices=["faithful", "fast"], help="physics (default: faithful, as "
                   "the paper measured; pass fast for the training profile)")
    e.add_argument("--max-steps", type=number, default=1000, help="episode time limit")
    e.add_argument("--seed", type=int, default=0)
    add_backend_flag(e)
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(fn=cmd_evaluate)
