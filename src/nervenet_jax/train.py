"""The whole PPO training run as one pure function: ``make_train(config) -> train(key)``.

Reset, rollouts (a ``lax.scan`` over batched env steps), GAE, the epochs of minibatch updates
and every iteration of the run are inside ``train``, so ``jax.jit(train)`` compiles the run and
``jax.jit(jax.vmap(train))(keys)`` trains many seeds (or learning rates) at once. Metrics reach
the host each iteration through ``jax.debug.callback``. ``make_chunked`` cuts the same run into
calls of a few iterations each that return their metrics instead: no host callbacks, so JAX's
persistent compilation cache can keep the program.
"""

from __future__ import annotations

import dataclasses
import math
import time
import typing
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from nervenet_jax import envs, models
from nervenet_jax import graph as graph_lib
from nervenet_jax.models import distribution
from nervenet_jax.ppo import (
    LossConfig,
    RunningStats,
    gae,
    init_stats,
    normalize,
    pool_stats,
    update_stats,
)
from nervenet_jax.ppo.losses import Batch, ppo_loss

LR_SCHEDULES = ("constant", "linear", "adaptive")
OBS_NORMS = ("entry", "kind")
TRAINABLE_MODELS = ("nervenet", "treenet", "mlp")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Every setting of a training run (defaults: paper appendix A and the original release)."""

    env: str = "CentipedeFour"
    model: str = "nervenet"
    total_steps: int = 1_000_000
    num_envs: int = 64
    unroll_length: int = 32
    num_minibatches: int = 4
    update_epochs: int = 10
    # PPO (paper section 4.3, appendix A.1)
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    kl_target: float = 0.01
    kl_coef: float = 0.1
    adaptive_kl_coef: bool = True
    learning_rate: float = 3e-4
    lr_schedule: str = "adaptive"
    max_grad_norm: float = 5.0
    normalize_observations: bool = True
    # the normaliser's statistics: per observation entry (entry, the original's) or pooled over
    # the nodes of one kind (kind: each slot of every node of a kind shares one mean and variance,
    # so a body of another size meets exactly the statistics its weights were trained with)
    obs_norm: str = "entry"
    obs_clip: float = 5.0
    normalize_advantages: bool = True
    reward_scale: float = 1.0
    # networks (paper section 4.2)
    hidden: int = 64
    kind_embed: int = 32
    prop_steps: int = 4
    aggregation: str = "mean"
    update: str = "gru"
    message_passing: str = "segment"
    output: str = "shared"
    value: str = "mlp"
    mlp_hidden: tuple[int, ...] = (64, 64)
    # every network matmul: float32 (default), bf16x3 / bf16x6 (tensor-core splits of float32), bf16
    matmul_precision: str = "float32"
    # how per-type layers are computed (same values, different speed): gather, select, stack, group
    typed_matmul: str = "gather"
    # memory layout of the GNN's node states (same values): node (N, B, H), the faster on a CPU
    # and on an H200 (docs/benchmarks.md, session 13), or batch (..., N, H)
    layout: str = "node"
    # how each matmul's weight gradient is computed (same values): dot (one matmul over the
    # whole batch, as autodiff writes it) or split (chunks of rows, then a sum: split-K)
    weight_grad: str = "dot"
    # message functions per edge type: undirected (the original's), directed (down and up the
    # tree apart) or tied (directed, as shared weights plus a per-direction difference that
    # starts at zero); see models.EDGE_DIRECTIONS
    edge_direction: str = "undirected"
    # with a direction: only messages up the tree sent by nodes of these kinds get a function
    # of their own; every other message, down the tree or up from another kind, uses its edge
    # type's one function (e.g. body,bodyupdown: directed along a centipede's spine, undirected
    # in its legs); empty: every kind
    directed_kinds: tuple[str, ...] = ()
    # "tied" only: after every optimiser step each direction's difference shrinks by the factor
    # (1 - learning_rate * direction_decay), decoupled from Adam (as AdamW's weight decay): a
    # difference the gradients push one way persists, one that only wanders with gradient noise
    # stays small (its spread settles near sqrt(learning_rate / (2 * direction_decay)))
    direction_decay: float = 0.0
    # how the propagation steps are looped (same values): unroll (a Python loop, the faster: the
    # PPO update 28% less on an H200, 16% less on a CPU; docs/benchmarks.md, session 39) or scan
    prop_loop: str = "unroll"
    # physics
    profile: str = "faithful"
    # how RK4 (the faithful profile) is stepped: rolled (the four stages in one loop, MJX's
    # forward dynamics compiled once, envs/integrate.py) or mjx (mjx.step: compiled four times)
    rk4_loop: str = envs.DEFAULT_RK4_LOOP
    max_episode_steps: int = 1000
    batch_mode: str = "auto"
    # >0: finished episodes restart from a pool of this many initial states sampled once per
    # run (a smaller, faster-compiling program); 0: from a freshly sampled state every time
    reset_pool: int = 0
    # host side: hand the parameters to ``on_params`` every this many iterations (0: never)
    checkpoint_every: int = 0
    # the first this many iterations of a run (or of a resume) fit the value function alone,
    # the policy, learning rate and KL coefficient held: a critic meeting new physics or a new
    # body catches up before its advantages move the policy (docs/results.md, session 28)
    value_warmup: int = 0

    @property
    def steps_per_iteration(self) -> int:
        return self.num_envs * self.unroll_length

    @property
    def num_iterations(self) -> int:
        return max(1, math.ceil(self.total_steps / self.steps_per_iteration))

    @property
    def minibatch_size(self) -> int:
        return self.steps_per_iteration // self.num_minibatches

    def gnn_spec(self) -> models.GNNSpec:
        """The GNN hyperparameters: the fields this config shares by name with ``GNNSpec``."""
        shared = set(models.GNNSpec._fields) & {f.name for f in dataclasses.fields(self)}
        return models.GNNSpec(**{name: getattr(self, name) for name in shared})

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown TrainConfig fields {unknown}")
        hints = typing.get_type_hints(cls)
        d = dict(d)
        for name, value in d.items():  # JSON lists back to the tuples the fields hold
            if typing.get_origin(hints[name]) is tuple:
                d[name] = tuple(typing.get_args(hints[name])[0](x) for x in value)
        return cls(**d)

    def validate(self) -> None:
        """``ValueError`` naming the first invalid field (checked before anything compiles)."""
        if self.env not in envs.names():
            raise ValueError(f"unknown environment {self.env!r}; known environments: "
                             f"{', '.join(envs.names())}")
        if self.model not in TRAINABLE_MODELS:
            extra = " (the random baseline is evaluated, not trained)" \
                if self.model == "random" else ""
            raise ValueError(f"unknown model {self.model!r}{extra}; choose one of "
                             f"{list(TRAINABLE_MODELS)}")
        if self.reset_pool < 0:
            raise ValueError(f"reset_pool must be >= 0 (0: fresh resets), got {self.reset_pool}")
        if self.checkpoint_every < 0:
            raise ValueError(f"checkpoint_every must be >= 0, got {self.checkpoint_every}")
        if not 0 <= self.value_warmup < self.num_iterations:
            raise ValueError(f"value_warmup must be >= 0 and below the run's {self.num_iterations} "
                             f"iterations, got {self.value_warmup}: raise total_steps or lower it")
        for name in ("total_steps", "num_envs", "unroll_length", "num_minibatches",
                     "update_epochs", "max_episode_steps", "hidden"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.steps_per_iteration % self.num_minibatches:
            raise ValueError(
                f"num_envs * unroll_length = {self.steps_per_iteration} is not divisible into "
                f"num_minibatches = {self.num_minibatches}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"unknown lr_schedule {self.lr_schedule!r}; choose one of "
                             f"{list(LR_SCHEDULES)}")
        if self.obs_norm not in OBS_NORMS:
            raise ValueError(f"unknown obs_norm {self.obs_norm!r}; choose one of "
                             f"{list(OBS_NORMS)}")
        if self.profile not in envs.PROFILES:
            raise ValueError(f"unknown profile {self.profile!r}; choose one of "
                             f"{sorted(envs.PROFILES)}")
        if self.rk4_loop not in envs.RK4_LOOPS:
            raise ValueError(f"unknown rk4_loop {self.rk4_loop!r}; choose one of "
                             f"{list(envs.RK4_LOOPS)}")
        if self.batch_mode not in envs.wrappers.BATCH_MODES:
            raise ValueError(f"unknown batch_mode {self.batch_mode!r}; choose one of "
                             f"{list(envs.wrappers.BATCH_MODES)}")
        for name in ("gamma", "gae_lambda"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("learning_rate", "kl_target", "clip_eps", "max_grad_norm", "obs_clip"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.matmul_precision not in models.MATMUL_PRECISIONS:
            raise ValueError(f"unknown matmul_precision {self.matmul_precision!r}; choose one of "
                             f"{list(models.MATMUL_PRECISIONS)}")
        if self.typed_matmul not in models.TYPED_MATMULS:
            raise ValueError(f"unknown typed_matmul {self.typed_matmul!r}; choose one of "
                             f"{list(models.TYPED_MATMULS)}")
        if self.layout not in models.LAYOUTS:
            raise ValueError(f"unknown layout {self.layout!r}; choose one of "
                             f"{list(models.LAYOUTS)}")
        if self.weight_grad not in models.WEIGHT_GRADS:
            raise ValueError(f"unknown weight_grad {self.weight_grad!r}; choose one of "
                             f"{list(models.WEIGHT_GRADS)}")
        if self.direction_decay < 0:
            raise ValueError(f"direction_decay must be >= 0, got {self.direction_decay}")
        if self.direction_decay and self.edge_direction != "tied":
            raise ValueError(f"direction_decay shrinks the differences of edge_direction "
                             f"'tied'; set edge_direction to 'tied' or direction_decay to 0 "
                             f"(edge_direction is {self.edge_direction!r})")
        if self.model in ("nervenet", "treenet"):
            models.check_spec(self.gnn_spec())


class Hyper(NamedTuple):
    """Scalar hyperparameters that may be traced, so one program can vmap over them."""

    learning_rate: jax.Array
    entropy_coef: jax.Array
    clip_eps: jax.Array
    kl_target: jax.Array
    run: jax.Array  # an integer label passed to the metrics callback (e.g. the seed index)

    @classmethod
    def from_config(cls, config: TrainConfig, run: int = 0) -> Hyper:
        return cls(jnp.float32(config.learning_rate), jnp.float32(config.entropy_coef),
                   jnp.float32(config.clip_eps), jnp.float32(config.kl_target), jnp.int32(run))

    @classmethod
    def per_run(cls, config: TrainConfig, runs: int) -> Hyper:
        """The config's values for ``runs`` vmapped runs, labelled 0 .. runs - 1."""
        base = cls.from_config(config)
        return cls(*(jnp.full((runs,), x) for x in base[:-1]),
                   run=jnp.arange(runs, dtype=jnp.int32))


class OptimizerState(NamedTuple):
    """Where the optimiser of a run stands: Adam's moments and step count (``opt_state``), and
    the learning rate and KL coefficient as the adaptive schedules left them."""

    opt_state: Any
    lr: jax.Array
    kl_coef: jax.Array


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


@dataclasses.dataclass(frozen=True, eq=False)
class Setup:
    """Everything static that ``train`` closes over: env, graph and network."""

    config: TrainConfig
    env: envs.MjxEnv
    graph: graph_lib.AgentGraph
    padded: graph_lib.PaddedGraph
    network: models.Network
    batched: envs.Batched


def runs_batching(backend: str | None = None) -> str:
    """How several runs share one program: ``vmap`` on accelerators, ``map`` on CPU.

    On CPU, jaxlib 0.10's batched LAPACK kernels (the Cholesky factorisation of MJX's Newton
    solver) fan a large batch out over XLA's thread pool and can wait on it for ever: runs
    vmapped together (3 x 32 Centipede envs) hung where one run's 32 envs never did. A
    ``lax.map`` over the runs keeps each physics batch at one run's size.
    """
    return "map" if (backend or jax.default_backend()) == "cpu" else "vmap"


def over_runs(train: Callable, batching: str | None = None) -> Callable:
    """``train`` over a leading axis of runs in every argument, batched as ``batching`` says
    (``vmap`` or ``map``; default ``runs_batching()``)."""
    batching = batching or runs_batching()
    if batching == "vmap":
        return jax.vmap(train)
    if batching != "map":
        raise ValueError(f"unknown runs batching {batching!r}; choose 'vmap' or 'map'")
    return lambda *args: jax.lax.map(lambda xs: train(*xs), args)


def make_setup(config: TrainConfig) -> Setup:
    """Build the env, its graph (the star graph for TreeNet) and the network."""
    config.validate()
    env = envs.make(config.env, profile=config.profile, max_steps=config.max_episode_steps,
                    rk4_loop=config.rk4_loop)
    graph = graph_lib.from_mjcf(env.mj_model, env.obs_spec, star=config.model == "treenet",
                                name=config.env)
    padded = graph_lib.pad(graph)
    network = models.make_network(config.model, padded, config.gnn_spec(), config.mlp_hidden)
    batched = envs.Batched(envs.AutoReset(env), config.batch_mode)
    return Setup(config, env, graph, padded, network, batched)


def make_optimizer(config: TrainConfig) -> optax.GradientTransformation:
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm),
                       optax.inject_hyperparams(optax.adam)(learning_rate=config.learning_rate))


def _set_lr(opt_state: Any, lr: jax.Array) -> Any:
    clip_state, adam_state = opt_state
    hp = dict(adam_state.hyperparams, learning_rate=lr)
    return (clip_state, adam_state._replace(hyperparams=hp))


def in_value_warmup(cfg: TrainConfig, iteration: jax.Array) -> jax.Array:
    """Whether ``iteration`` (counted from the start of this run) fits the value function alone."""
    return jnp.asarray(iteration) < cfg.value_warmup


def hold_policy(tree: dict[str, Any], hold: jax.Array) -> dict[str, Any]:
    """``tree`` (gradients or updates shaped like the parameters) with every entry outside the
    value function's (``tree["value"]``) zeroed where ``hold``."""
    return {k: v if k == "value" else jax.tree_util.tree_map(
        lambda x: jnp.where(hold, jnp.zeros_like(x), x), v) for k, v in tree.items()}


def decay_directions(params: dict[str, Any], rate: jax.Array) -> dict[str, Any]:
    """``params`` with every "tied" direction difference (the leaves under a ``message_delta``
    key, wherever a GNN sits in the tree) scaled by ``1 - rate``; other parameters untouched."""
    def scale(path: tuple, x: jax.Array) -> jax.Array:
        under = any(getattr(k, "key", None) == "message_delta" for k in path)
        return (1.0 - rate) * x if under else x

    return jax.tree_util.tree_map_with_path(scale, params)


def make_sgd(cfg: TrainConfig, net: models.Network, act_mask: jax.Array,
             optimizer: optax.GradientTransformation,
             ) -> Callable[[TrainState, Batch, Hyper], tuple[TrainState, dict]]:
    """The PPO update of one iteration: ``update_epochs`` passes of shuffled minibatch steps.

    ``sgd(ts, batch, hyper)`` reads ``params``, ``opt_state``, ``key``, ``lr`` and ``kl_coef``
    of ``ts`` and returns it with new parameters, optimiser state and key, and the mean losses.
    """

    def sgd(ts: TrainState, batch: Batch, hyper: Hyper) -> tuple[TrainState, dict]:
        warm = in_value_warmup(cfg, ts.iteration)
        loss_cfg = LossConfig(hyper.clip_eps, cfg.value_coef, hyper.entropy_coef,
                              cfg.normalize_advantages)
        grad_fn = jax.value_and_grad(
            lambda p, mb: ppo_loss(net.apply, p, mb, act_mask, ts.kl_coef, loss_cfg),
            has_aux=True)

        def epoch(carry, key):
            params, opt_state = carry
            with jax.named_scope("shuffle"):
                perm = jax.random.permutation(key, cfg.steps_per_iteration)
                shuffled = jax.tree_util.tree_map(
                    lambda x: x[perm].reshape((cfg.num_minibatches, -1) + x.shape[1:]), batch)

            def minibatch(carry, mb):
                params, opt_state = carry
                with jax.named_scope("loss_grad"):
                    (_, info), grads = grad_fn(params, mb)
                with jax.named_scope("optimizer"):
                    if cfg.value_warmup:  # no selects in the loop of runs without a warm-up
                        grads = hold_policy(grads, warm)
                    updates, opt_state = optimizer.update(grads, opt_state, params)
                    if cfg.value_warmup:
                        updates = hold_policy(updates, warm)
                    params = optax.apply_updates(params, updates)
                    if cfg.direction_decay:  # held with the policy during a value warm-up
                        rate = ts.lr * cfg.direction_decay
                        params = decay_directions(
                            params, jnp.where(warm, 0.0, rate) if cfg.value_warmup else rate)
                return (params, opt_state), info

            return jax.lax.scan(minibatch, (params, opt_state), shuffled)

        key, k_epochs = jax.random.split(ts.key)
        opt_state = _set_lr(ts.opt_state, ts.lr)
        (params, opt_state), infos = jax.lax.scan(
            epoch, (ts.params, opt_state), jax.random.split(k_epochs, cfg.update_epochs))
        info = jax.tree_util.tree_map(jnp.mean, infos)
        last_kl = jnp.mean(infos["kl"][-1])
        return ts._replace(params=params, opt_state=opt_state, key=key), dict(info, kl=last_kl)

    return sgd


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
               setup: Setup | None = None, on_params: ParamsCallback | None = None,
               ) -> Callable[..., tuple[TrainState, dict]]:
    """A pure ``train(key, hyper=None, init=None) -> (final TrainState, metrics per iteration)``.

    ``callback(run, iteration, metrics)`` is called on the host after every iteration (once per
    seed under ``vmap``); ``on_params(run, iteration, params, obs_stats, optimizer)`` every
    ``config.checkpoint_every`` iterations (periodic checkpoints, ``optimizer`` an
    ``OptimizerState`` to resume from); ``hyper`` (a ``Hyper``) overrides scalar hyperparameters.
    ``init`` (an ``Init`` or ``(params, obs_stats)``) starts from a checkpoint, with its
    optimiser state when it carries one. JAX's persistent compilation cache does not keep a
    program with callbacks; ``make_chunked`` builds the same run without them.
    """
    program = make_program(config, callback, setup, on_params)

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


def make_chunked(config: TrainConfig, length: int, setup: Setup | None = None) -> Chunked:
    """The run ``make_train(config)`` builds, cut into calls of ``length`` iterations.

    Nothing in it calls back to the host: metrics come back from each call, so the host writes
    them and saves periodic checkpoints between calls, and JAX's persistent compilation cache
    can keep both programs (``runner.run_training`` with ``iterations_per_call``). ``first`` is
    a traced argument: one compiled ``run`` serves every call. Same key, same result as
    ``make_train`` up to float rounding (the two programs fuse differently).
    """
    if length <= 0:
        raise ValueError(f"iterations per call must be positive, got {length}")
    program = make_program(config, None, setup)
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


def compile_in_calls(config: TrainConfig, length: int, args: tuple, callback: MetricsCallback,
                     on_params: ParamsCallback | None = None, setup: Setup | None = None,
                     batching: str | None = None) -> Callable[[], TrainState]:
    """Compile ``make_chunked(config, length)`` over the runs of ``args`` (``(keys, hyper)``
    or ``(keys, hyper, init)``, a leading axis of runs, batched by ``over_runs``); return the
    host loop that runs it to the end and gives back the final (batched) ``TrainState``.

    After each call the loop hands every iteration's metrics to ``callback(run, iteration,
    metrics, seconds=...)`` (``iteration`` counted from 1, ``seconds`` that iteration's share of
    the call's wall time, per run) and, at the end of a call in which a multiple of
    ``config.checkpoint_every`` falls, every run's parameters to ``on_params`` (as
    ``make_train`` does from inside its program). Compiling happens here, not in the loop.
    """
    batching = batching or runs_batching()
    chunked = make_chunked(config, length, setup)
    runs, every = len(args[0]), config.checkpoint_every

    def run(ts: TrainState, hyper: Hyper, pool: Any, first: jax.Array):
        return over_runs(lambda t, h, p: chunked.run(t, h, p, first), batching)(ts, hyper, pool)

    lowered = jax.jit(over_runs(chunked.start, batching)).lower(*args)
    start = lowered.compile()
    ts_info, pool_info = lowered.out_info
    call = jax.jit(run, donate_argnums=0).lower(
        ts_info, args[1], pool_info, jax.ShapeDtypeStruct((), jnp.int32)).compile()

    def loop() -> TrainState:
        ts, pool = start(*args)
        for first in chunked.firsts():
            t0 = time.perf_counter()
            ts, metrics = call(ts, args[1], pool, jnp.int32(first))
            metrics = jax.device_get(metrics)
            n = min(chunked.length, chunked.num_iterations - first)
            # under lax.map the runs go one after another, each taking its share of the call
            seconds = (time.perf_counter() - t0) / n / (1 if batching == "vmap" else runs)
            for r in range(runs):
                for j in range(n):
                    callback(r, first + j + 1, {k: float(v[r, j]) for k, v in metrics.items()},
                             seconds=seconds)
            if on_params is not None and every and (first + n) // every > first // every:
                host = jax.device_get((ts.params, ts.obs_stats,
                                       OptimizerState(ts.opt_state, ts.lr, ts.kl_coef)))
                for r in range(runs):
                    params, stats, optimizer = jax.tree_util.tree_map(lambda x, r=r: x[r], host)
                    on_params(r, first + n, params, stats, optimizer)
        return ts

    return loop


def make_program(config: TrainConfig, callback: MetricsCallback | None = None,
                 setup: Setup | None = None, on_params: ParamsCallback | None = None,
                 ) -> Program:
    """The start, iteration and snapshot of a run (``make_train``'s arguments)."""
    setup = setup or make_setup(config)
    cfg, net, benv = setup.config, setup.network, setup.batched
    act_mask = setup.padded.act_mask.astype(jnp.float32)
    n_act, n_envs, n_iter = setup.env.action_size, cfg.num_envs, cfg.num_iterations
    optimizer = make_optimizer(cfg)

    groups = (graph_lib.observation_groups(setup.graph, setup.padded.observation_size)
              if cfg.obs_norm == "kind" else None)

    def observe(stats: RunningStats, obs: jax.Array) -> jax.Array:
        return normalize(stats, obs, cfg.obs_clip) if cfg.normalize_observations else obs

    def absorb(stats: RunningStats, obs: jax.Array) -> RunningStats:
        stats = update_stats(stats, obs)
        return stats if groups is None else pool_stats(stats, groups)

    def policy_step(params, stats, obs, key):
        norm_obs = observe(stats, obs)
        mean, log_std, value = net.apply(params, norm_obs)
        action = distribution.sample(key, mean, log_std)
        return norm_obs, action, distribution.log_prob(action, mean, log_std, act_mask), mean, \
            log_std, value

    def rollout(ts: TrainState, pool: Any) -> tuple[TrainState, Transition]:
        def step(carry, _):
            env_state, key = carry
            key, k_act = jax.random.split(key)
            obs = env_state.obs
            with jax.named_scope("policy"):
                norm_obs, action, logp, mean, log_std, value = policy_step(
                    ts.params, ts.obs_stats, obs, k_act)
            with jax.named_scope("env_step"):
                nxt = benv.step(env_state, action[..., :n_act], pool)
            ep = nxt.info["episode"]
            tr = Transition(obs, norm_obs, action, logp, mean, log_std, value,
                            nxt.reward * cfg.reward_scale, nxt.done.astype(jnp.float32),
                            nxt.terminated.astype(jnp.float32), nxt.info["final_obs"],
                            ep["return"], ep["length"], ep["distance"])
            return (nxt, key), tr

        (env_state, key), traj = jax.lax.scan(step, (ts.env_state, ts.key), None,
                                              length=cfg.unroll_length)
        return ts._replace(env_state=env_state, key=key), traj

    sgd = make_sgd(cfg, net, act_mask, optimizer)

    def adapt(ts: TrainState, kl: jax.Array, hyper: Hyper) -> TrainState:
        kl_coef = ts.kl_coef
        if cfg.adaptive_kl_coef:
            kl_coef = jnp.where(kl > 1.5 * hyper.kl_target, kl_coef * 2.0, kl_coef)
            kl_coef = jnp.where(kl < hyper.kl_target / 1.5, kl_coef / 2.0, kl_coef)
            kl_coef = jnp.clip(kl_coef, 1e-4, 100.0)
        lr = ts.lr
        if cfg.lr_schedule == "adaptive":
            lr = jnp.where(kl > 2.0 * hyper.kl_target, lr / 2.0, lr)
            lr = jnp.where(kl < hyper.kl_target / 2.0, lr * 1.5, lr)
            lr = jnp.clip(lr, hyper.learning_rate * 1e-3, hyper.learning_rate * 10.0)
        elif cfg.lr_schedule == "linear":
            frac = 1.0 - (ts.iteration + 1.0) / n_iter
            lr = hyper.learning_rate * jnp.maximum(frac, 0.0)
        if cfg.value_warmup:  # the policy did not move: nothing to adapt to
            warm = in_value_warmup(cfg, ts.iteration)
            kl_coef = jnp.where(warm, ts.kl_coef, kl_coef)
            if cfg.lr_schedule == "adaptive":
                lr = jnp.where(warm, ts.lr, lr)
        return ts._replace(kl_coef=kl_coef, lr=lr)

    def snapshot(i: jax.Array, ts: TrainState, hyper: Hyper) -> None:
        if on_params is None or cfg.checkpoint_every <= 0:
            return
        # ``i`` is the scan index, never batched by vmap, so this stays a real branch.
        jax.lax.cond((i + 1) % cfg.checkpoint_every == 0,
                     lambda: jax.debug.callback(_params_callback(on_params), hyper.run,
                                                ts.iteration, ts.params, ts.obs_stats,
                                                OptimizerState(ts.opt_state, ts.lr,
                                                               ts.kl_coef)),
                     lambda: None)

    def iteration(ts: TrainState, hyper: Hyper, pool: Any) -> tuple[TrainState, dict]:
        ts, traj = rollout(ts, pool)
        with jax.named_scope("bootstrap_value"):
            _, _, next_values = net.apply(ts.params, observe(ts.obs_stats, traj.final_obs))
        with jax.named_scope("gae"):
            adv, targets = gae(traj.reward, traj.value, next_values, traj.terminated, traj.done,
                               cfg.gamma, cfg.gae_lambda)
        flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731
        batch = Batch(flat(traj.norm_obs), flat(traj.action), flat(traj.log_prob),
                      flat(traj.mean), flat(traj.log_std), flat(adv), flat(targets))
        ts, info = sgd(ts, batch, hyper)
        lr_used = ts.lr
        ts = adapt(ts, info["kl"], hyper)
        if cfg.normalize_observations:
            with jax.named_scope("obs_stats"):
                ts = ts._replace(obs_stats=absorb(ts.obs_stats, traj.obs))
        ts = ts._replace(iteration=ts.iteration + 1)
        metrics = dict(info, **_episode_metrics(traj), learning_rate=lr_used,
                       kl_coef=ts.kl_coef, env_steps=ts.iteration * cfg.steps_per_iteration,
                       mean_reward=jnp.mean(traj.reward) / cfg.reward_scale)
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
            env_state, pool = benv.begin(k_env, n_envs, cfg.reset_pool)
        opt_state = optimizer.init(params)
        ts = TrainState(params, opt_state, init_stats(setup.padded.observation_size), env_state,
                        k_train, jnp.float32(cfg.kl_coef), jnp.float32(hyper.learning_rate),
                        jnp.int32(0))
        if init is not None:
            ts = ts._replace(obs_stats=init.obs_stats)
            if init.optimizer is not None:
                ts = ts._replace(opt_state=init.optimizer.opt_state, lr=init.optimizer.lr,
                                 kl_coef=init.optimizer.kl_coef)
        elif cfg.normalize_observations:
            ts = ts._replace(obs_stats=absorb(ts.obs_stats, env_state.obs))
        return ts, pool

    return Program(start, iteration, snapshot, n_iter)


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
