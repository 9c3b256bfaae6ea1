"""The whole PPO training run as one pure function: ``make_train(config) -> train(key)``.

Reset, rollouts (a ``lax.scan`` over batched env steps), GAE, the epochs of minibatch updates
and every iteration of the run are inside ``train``, so ``jax.jit(train)`` compiles the run and
``jax.jit(jax.vmap(train))(keys)`` trains many seeds (or learning rates) at once. Metrics reach
the host each iteration through ``jax.debug.callback``. ``make_chunked`` cuts the same run into
calls of a few iterations each that return their metrics instead: no host callbacks, so JAX's
persistent compilation cache can keep the program.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from nervenet_jax import envs, factory
from nervenet_jax.bodies import BodySet
from nervenet_jax.config import TrainConfig
from nervenet_jax.models import distribution
from nervenet_jax.ppo import (
    OptimizerState,
    RunningStats,
    gae,
)
from nervenet_jax.ppo.losses import Batch
from nervenet_jax.ppo.update import in_value_warmup, make_sgd
from nervenet_jax.sharding import Layout


class Hyper(NamedTuple):
    """Scalar hyperparameters that may be traced, so one program can vmap over them."""

    learning_rate: jax.Array
    entropy_coef: jax.Array
    clip_eps: jax.Array
    kl_target: jax.Array
    run: jax.Array  # an integer label passed to the metrics callback (e.g. the seed index)

    @classmethod
    def from_config(cls, config: TrainConfig, run: int = 0) -> Hyper:
        p = config.ppo
        return cls(jnp.float32(p.learning_rate), jnp.float32(p.entropy_coef),
                   jnp.float32(p.clip_eps), jnp.float32(p.kl_target), jnp.int32(run))

    @classmethod
    def per_run(cls, config: TrainConfig, runs: int) -> Hyper:
        """The config's values for ``runs`` vmapped runs, labelled 0 .. runs - 1."""
        base = cls.from_config(config)
        return cls(*(jnp.full((runs,), x) for x in base[:-1]),
                   run=jnp.arange(runs, dtype=jnp.int32))


class Init(NamedTuple):
    """Where a run starts: parameters and observation normaliser (fine-tuning), and to continue
    a run where it stopped also its ``OptimizerState`` (None: the optimiser starts afresh)."""

    params: Any
    obs_stats: RunningStats
    optimizer: OptimizerState | None = None


def stack_inits(inits: Sequence[Init | tuple[Any, RunningStats]]) -> Init:
    """Starting points (``Init`` or ``(params, obs_stats)``) of several runs as one batch for
    ``vmap(train)``; either every run carries an optimiser state or none does."""
    starts = [Init(*x) for x in inits]
    with_opt = [x.optimizer is not None for x in starts]
    if any(with_opt) and not all(with_opt):
        raise ValueError("some starting points carry an optimiser state and some do not; give "
                         "all of them one (resume) or none (fine-tune from parameters)")

    def stack(*xs):
        return jnp.stack(xs)

    return jax.tree_util.tree_map(stack, *starts)


class TrainState(NamedTuple):
    params: Any
    opt_state: Any
    obs_stats: RunningStats
    env_state: envs.State
    key: jax.Array
    kl_coef: jax.Array
    lr: jax.Array
    iteration: jax.Array


class Transition(NamedTuple):
    obs: jax.Array  # raw observations
    norm_obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    mean: jax.Array
    log_std: jax.Array
    value: jax.Array
    reward: jax.Array
    done: jax.Array
    terminated: jax.Array
    final_obs: jax.Array
    ep_return: jax.Array
    ep_length: jax.Array
    ep_distance: jax.Array
    nonfinite: jax.Array  # 1 where the physics went non-finite (the env reset that episode)


def runs_batching(backend: str | None = None) -> str:
    """How several runs share one program: ``vmap`` on accelerators, ``map`` on CPU.

    On CPU, jaxlib 0.10's batched LAPACK kernels (the Cholesky factorisation of MJX's Newton
    solver) fan a large batch out over XLA's thread pool and can wait on it for ever: runs
    vmapped together (3 x 32 Centipede envs) hung where one run's 32 envs never did. A
    ``lax.map`` over the runs keeps each physics batch at one run's size.
    """
    return "map" if (backend or jax.default_backend()) == "cpu" else "vmap"


def over_runs(train: Callable, batching: str | None = None,
              layout: Layout | None = None) -> Callable:
    """``train`` over a leading axis of runs in every argument, batched as ``batching`` says
    (``vmap`` or ``map``; default ``runs_batching()``); when ``layout`` splits vmapped runs
    over devices, each device group trains its own runs (``Layout.over_runs``)."""
    batching = batching or runs_batching()
    if batching == "vmap":
        return jax.vmap(train) if layout is None else layout.over_runs(jax.vmap(train))
    if batching != "map":
        raise ValueError(f"unknown runs batching {batching!r}; choose 'vmap' or 'map'")
    return lambda *args: jax.lax.map(lambda xs: train(*xs), args)


# The ``jax.named_scope`` of each phase of a training program, in the order they run; a
# profiler trace is summed by these (``bench.trace_scopes``, ``experiments/profile_train.py``).
# "loss_grad" holds the PPO loss's forward and backward passes, "env_step" the physics and the
# env's auto-reset, "policy" the rollout's forward passes and action sampling.
PHASES = ("begin", "policy", "env_step", "bootstrap_value", "gae", "shuffle", "loss_grad",
          "optimizer", "obs_stats")

MetricsCallback = Callable[[int, int, dict[str, float]], None]
ParamsCallback = Callable[[int, int, Any, RunningStats, OptimizerState], None]


class Program(NamedTuple):
    """The pieces a training run is made of (``make_program``): ``start(key, hyper=None,
    init=None) -> (TrainState, pool)`` resets the envs and builds the first state (``pool``: the
    reset pool, ``None`` without one); ``iteration(ts, hyper, pool) -> (ts, metrics)`` is one
    rollout and PPO update; ``snapshot(i, ts, hyper)`` hands the parameters to ``on_params``
    after scan index ``i`` when a periodic checkpoint is due (a no-op without ``on_params``)."""

    start: Callable[..., tuple[TrainState, Any]]
    iteration: Callable[[TrainState, Hyper, Any], tuple[TrainState, dict]]
    snapshot: Callable[[jax.Array, TrainState, Hyper], None]
    num_iterations: int


def make_train(config: TrainConfig, callback: MetricsCallback | None = None,
               setup: factory.Setup | None = None, on_params: ParamsCallback | None = None,
               layout: Layout | None = None) -> Callable[..., tuple[TrainState, dict]]:
    """A pure ``train(key, hyper=None, init=None) -> (final TrainState, metrics per iteration)``.

    ``callback(run, iteration, metrics)`` is called on the host after every iteration (once per
    seed under ``vmap``); ``on_params(run, iteration, params, obs_stats, optimizer)`` every
    ``config.run.checkpoint_every`` iterations (periodic checkpoints, ``optimizer`` an
    ``OptimizerState`` to resume from); ``hyper`` (a ``Hyper``) overrides scalar hyperparameters.
    ``init`` (an ``Init`` or ``(params, obs_stats)``) starts from a checkpoint, with its
    optimiser state when it carries one. ``layout`` (a ``sharding.Layout``) splits the env
    batch over devices. JAX's persistent compilation cache does not keep a program with
    callbacks; ``make_chunked`` builds the same run without them.
    """
    program = make_program(config, callback, setup, on_params, layout)

    def train(key: jax.Array, hyper: Hyper | None = None,
              init: Init | tuple[Any, RunningStats] | None = None) -> tuple[TrainState, dict]:
        hyper = hyper if hyper is not None else Hyper.from_config(config)
        ts, pool = program.start(key, hyper, init)

        def body(t: TrainState, i: jax.Array) -> tuple[TrainState, dict]:
            t, metrics = program.iteration(t, hyper, pool)
            program.snapshot(i, t, hyper)
            return t, metrics

        return jax.lax.scan(body, ts, jnp.arange(program.num_iterations))

    return train


class Chunked(NamedTuple):
    """A training run as calls from the host (``make_chunked``): ``start(key, hyper=None,
    init=None) -> (TrainState, pool)``, then ``run(ts, hyper, pool, first) -> (ts, metrics)``
    for ``first`` = 0, ``length``, 2 * ``length`` ... below ``num_iterations``. Each call runs
    ``length`` iterations (metrics stacked along a leading axis of that size); iterations past
    the run's end are skipped, their metrics zero (to be dropped)."""

    start: Callable[..., tuple[TrainState, Any]]
    run: Callable[[TrainState, Hyper, Any, jax.Array], tuple[TrainState, dict]]
    length: int
    num_iterations: int

    def firsts(self) -> range:
        """The first iteration of every call of a whole run."""
        return range(0, self.num_iterations, self.length)


def make_chunked(config: TrainConfig, length: int, setup: factory.Setup | None = None,
                 layout: Layout | None = None) -> Chunked:
    """The run ``make_train(config)`` builds, cut into calls of ``length`` iterations.

    Nothing in it calls back to the host: metrics come back from each call, so the host writes
    them and saves periodic checkpoints between calls, and JAX's persistent compilation cache
    can keep both programs (``driver.run_training`` with ``iterations_per_call``). ``first`` is
    a traced argument: one compiled ``run`` serves every call. Same key, same result as
    ``make_train`` up to float rounding (the two programs fuse differently).
    """
    if length <= 0:
        raise ValueError(f"iterations per call must be positive, got {length}")
    program = make_program(config, None, setup, layout=layout)
    n_iter = program.num_iterations
    length = min(length, n_iter)

    def run(ts: TrainState, hyper: Hyper, pool: Any, first: jax.Array
            ) -> tuple[TrainState, dict]:
        def step(t: TrainState) -> tuple[TrainState, dict]:
            return program.iteration(t, hyper, pool)

        ragged = n_iter % length != 0  # the last call runs past the end: skip those iterations
        if ragged:
            shapes = jax.eval_shape(lambda t: step(t)[1], ts)
            blank = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

        def body(t: TrainState, j: jax.Array) -> tuple[TrainState, dict]:
            if not ragged:
                return step(t)
            return jax.lax.cond(first + j < n_iter, step, lambda x: (x, blank), t)

        return jax.lax.scan(body, ts, jnp.arange(length))

    return Chunked(program.start, run, length, n_iter)


def make_program(config: TrainConfig, callback: MetricsCallback | None = None,
                 setup: factory.Setup | None = None, on_params: ParamsCallback | None = None,
                 layout: Layout | None = None) -> Program:
    """The start, iteration and snapshot of a run (``make_train``'s arguments).

    With several bodies (``--env A,B,C``) every iteration rolls out ``num_envs`` envs of each
    body and updates the one policy on equal shares of every body's steps: each minibatch
    holds as many steps of each body, the loss is the mean of the bodies' PPO losses, so its
    gradient is the mean of their gradients (paper appendix A.4). ``layout`` splits each
    body's env batch over devices (``sharding.Layout``): the physics runs on each device's
    own envs, everything else on the whole batch.
    """
    setup = setup or factory.make_setup(config)
    cfg, net = setup.config, setup.network
    bodies = BodySet.from_setup(setup, pooled=cfg.network.obs_norm == "kind", layout=layout)
    act_mask = setup.padded.act_mask.astype(jnp.float32)
    step_mask = act_mask[:, None, :] if bodies.multi else act_mask  # against (B, n, A)
    n_envs, n_iter = cfg.run.num_envs, cfg.num_iterations
    optimizer = factory.optimizer(cfg)

    def observe(stats: RunningStats, obs: jax.Array) -> jax.Array:
        if not cfg.network.normalize_observations:
            return obs
        return bodies.normalize(stats, obs, cfg.network.obs_clip)

    def policy_step(params, stats, obs, key):
        norm_obs = observe(stats, obs)
        mean, log_std, value = net.apply(params, norm_obs)
        action = distribution.sample(key, mean, log_std)
        return norm_obs, action, distribution.log_prob(action, mean, log_std, step_mask), mean, \
            log_std, value

    def rollout(ts: TrainState, pool: Any) -> tuple[TrainState, Transition]:
        def step(carry, _):
            env_state, key = carry
            key, k_act = jax.random.split(key)
            obs = bodies.obs(env_state)
            with jax.named_scope("policy"):
                norm_obs, action, logp, mean, log_std, value = policy_step(
                    ts.params, ts.obs_stats, obs, k_act)
            with jax.named_scope("env_step"):
                nxt = bodies.step(env_state, action, pool)

            def field(f):
                return bodies.gather(nxt, f)

            tr = Transition(obs, norm_obs, action, logp, mean, log_std, value,
                            field(lambda s: s.reward) * cfg.ppo.reward_scale,
                            field(lambda s: s.done.astype(jnp.float32)),
                            field(lambda s: s.terminated.astype(jnp.float32)),
                            bodies.gather(nxt, lambda s: s.info["final_obs"], observation=True),
                            field(lambda s: s.info["episode"]["return"]),
                            field(lambda s: s.info["episode"]["length"]),
                            field(lambda s: s.info["episode"]["distance"]),
                            field(lambda s: s.metrics["nonfinite"]))
            return (nxt, key), tr

        (env_state, key), traj = jax.lax.scan(step, (ts.env_state, ts.key), None,
                                              length=cfg.run.unroll_length)
        return ts._replace(env_state=env_state, key=key), traj

    sgd = make_sgd(cfg, net, act_mask, optimizer)

    def adapt(ts: TrainState, kl: jax.Array, hyper: Hyper) -> TrainState:
        kl_coef = ts.kl_coef
        if cfg.ppo.adaptive_kl_coef:
            kl_coef = jnp.where(kl > 1.5 * hyper.kl_target, kl_coef * 2.0, kl_coef)
            kl_coef = jnp.where(kl < hyper.kl_target / 1.5, kl_coef / 2.0, kl_coef)
            kl_coef = jnp.clip(kl_coef, 1e-4, 100.0)
        lr = ts.lr
        if cfg.ppo.lr_schedule == "adaptive":
            lr = jnp.where(kl > 2.0 * hyper.kl_target, lr / 2.0, lr)
            lr = jnp.where(kl < hyper.kl_target / 2.0, lr * 1.5, lr)
            lr = jnp.clip(lr, hyper.learning_rate * 1e-3, hyper.learning_rate * 10.0)
        elif cfg.ppo.lr_schedule == "linear":
            frac = 1.0 - (ts.iteration + 1.0) / n_iter
            lr = hyper.learning_rate * jnp.maximum(frac, 0.0)
        if cfg.ppo.value_warmup:  # the policy did not move: nothing to adapt to
            warm = in_value_warmup(cfg, ts.iteration)
            kl_coef = jnp.where(warm, ts.kl_coef, kl_coef)
            if cfg.ppo.lr_schedule == "adaptive":
                lr = jnp.where(warm, ts.lr, lr)
        return ts._replace(kl_coef=kl_coef, lr=lr)

    def snapshot(i: jax.Array, ts: TrainState, hyper: Hyper) -> None:
        if on_params is None or cfg.run.checkpoint_every <= 0:
            return
        # ``i`` is the scan index, never batched by vmap, so this stays a real branch.
        jax.lax.cond((i + 1) % cfg.run.checkpoint_every == 0,
                     lambda: jax.debug.callback(_params_callback(on_params), hyper.run,
                                                ts.iteration, ts.params, ts.obs_stats,
                                                OptimizerState(ts.opt_state, ts.lr,
                                                               ts.kl_coef)),
                     lambda: None)

    def iteration(ts: TrainState, hyper: Hyper, pool: Any) -> tuple[TrainState, dict]:
        ts, traj = rollout(ts, pool)
        with jax.named_scope("bootstrap_value"):
            next_values = bodies.values(net, ts.params, observe(ts.obs_stats, traj.final_obs))
        with jax.named_scope("gae"):
            adv, targets = gae(traj.reward, traj.value, next_values, traj.terminated, traj.done,
                               cfg.ppo.gamma, cfg.ppo.gae_lambda)
        flat = bodies.to_batch
        batch = Batch(flat(traj.norm_obs), flat(traj.action), flat(traj.log_prob),
                      flat(traj.mean), flat(traj.log_std), flat(adv), flat(targets))
        ts, info = sgd(ts, batch, hyper)
        lr_used = ts.lr
        ts = adapt(ts, info["kl"], hyper)
        if cfg.network.normalize_observations:
            with jax.named_scope("obs_stats"):
                ts = ts._replace(obs_stats=bodies.absorb(ts.obs_stats, traj.obs))
        ts = ts._replace(iteration=ts.iteration + 1)
        metrics = dict(info, **_episode_metrics(traj), learning_rate=lr_used,
                       kl_coef=ts.kl_coef, env_steps=ts.iteration * cfg.steps_per_iteration,
                       mean_reward=jnp.mean(traj.reward) / cfg.ppo.reward_scale,
                       nonfinite=jnp.sum(traj.nonfinite))
        if bodies.multi:  # each body's, and the mean of the bodies' returns
            metrics.update(_body_metrics(traj, bodies.names, cfg.ppo.reward_scale))
            metrics["episode_return"] = jnp.nanmean(jnp.stack(
                [metrics[f"{name}/episode_return"] for name in bodies.names]))
        if callback is not None:
            jax.debug.callback(_host_callback(callback), hyper.run, ts.iteration, metrics)
        return ts, metrics

    def start(key: jax.Array, hyper: Hyper | None = None,
              init: Init | tuple[Any, RunningStats] | None = None) -> tuple[TrainState, Any]:
        hyper = hyper if hyper is not None else Hyper.from_config(cfg)
        init = None if init is None else Init(*init)
        k_init, k_env, k_train = jax.random.split(key, 3)
        params = net.init(k_init) if init is None else init.params
        with jax.named_scope("begin"):
            env_state, pool = bodies.begin(k_env, n_envs, cfg.perf.reset_pool)
        opt_state = optimizer.init(params)
        ts = TrainState(params, opt_state, bodies.init_stats(), env_state,
                        k_train, jnp.float32(cfg.ppo.kl_coef), jnp.float32(hyper.learning_rate),
                        jnp.int32(0))
        if init is not None:
            ts = ts._replace(obs_stats=init.obs_stats)
            if init.optimizer is not None:
                ts = ts._replace(opt_state=init.optimizer.opt_state, lr=init.optimizer.lr,
                                 kl_coef=init.optimizer.kl_coef)
        elif cfg.network.normalize_observations:
            ts = ts._replace(obs_stats=bodies.absorb(ts.obs_stats, bodies.obs(env_state), 0))
        return ts, pool

    return Program(start, iteration, snapshot, n_iter)


def _body_metrics(traj: Transition, names: tuple[str, ...], reward_scale: float
                  ) -> dict[str, jax.Array]:
    """``<body>/<metric>`` of every body of a several-body rollout (``(T, B, n)`` fields)."""
    out = {}
    for b, name in enumerate(names):
        part = jax.tree_util.tree_map(lambda x, b=b: x[:, b], traj)
        for key, value in _episode_metrics(part).items():
            out[f"{name}/{key}"] = value
        out[f"{name}/mean_reward"] = jnp.mean(part.reward) / reward_scale
    return out


def _episode_metrics(traj: Transition) -> dict[str, jax.Array]:
    """Statistics of the episodes that finished during a rollout (NaN when none did)."""
    done = traj.done
    count = jnp.sum(done)
    safe = jnp.maximum(count, 1.0)
    nan = jnp.float32(jnp.nan)

    def mean(x):
        return jnp.where(count > 0, jnp.sum(x * done) / safe, nan)

    return {
        "episodes": count,
        "episode_return": mean(traj.ep_return),
        "episode_return_max": jnp.where(count > 0, jnp.max(jnp.where(done > 0, traj.ep_return,
                                                                     -jnp.inf)), nan),
        "episode_length": mean(traj.ep_length.astype(jnp.float32)),
        "episode_distance": mean(traj.ep_distance),
    }


def _params_callback(on_params: ParamsCallback) -> Callable:
    def host(run, it, params, stats, optimizer):
        on_params(int(run), int(it), params, stats, optimizer)

    return host


def _host_callback(callback: MetricsCallback) -> Callable:
    def host(run, it, metrics):
        callback(int(run), int(it), {k: float(v) for k, v in metrics.items()})

    return host
