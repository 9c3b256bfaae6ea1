"""One documented training configuration, made of five frozen blocks.

``TrainConfig`` = ``env`` (the agent and its physics) + ``network`` (the policy and value
networks, the observation normaliser) + ``ppo`` (the algorithm) + ``run`` (steps, batch, seeds,
checkpoints) + ``perf`` (settings that change speed, never results). Every field keeps the name
of its command-line flag (``num_envs`` is ``--num-envs``; ``EnvConfig.name`` is ``--env``), so
``TrainConfig.from_flat(num_envs=8)`` and ``cfg.replace(num_envs=8)`` take flag names. Each
block validates itself; ``TrainConfig.validate`` adds the checks across blocks. Defaults are
those of paper appendix A and the original release.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any

from nervenet_jax import envs, models

LR_SCHEDULES = ("constant", "linear", "adaptive")
OBS_NORMS = ("entry", "kind")
TRAINABLE_MODELS = ("nervenet", "treenet", "mlp", "mlp-bind", "mlp-sharing", "mlp-aggregation")
CONFIG_VERSION = 2


def _flag(name: str, help: str) -> dict[str, str]:
    """Field metadata: the flag's name (without ``--``, underscores) and its help line."""
    return {"flag": name, "help": help}


def _doc(help: str) -> dict[str, str]:
    return {"help": help}


def _one_of(block: str, name: str, value: str, allowed: Any) -> None:
    if value not in allowed:
        raise ValueError(f"--{name.replace('_', '-')}: unknown {block} setting {value!r}; "
                         f"choose one of {sorted(allowed)}")


def _positive(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"--{name.replace('_', '-')} must be positive, got {value}")


def _non_negative(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (value >= 0 and math.isfinite(value)):
            raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {value}")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """What the agent is and where it lives."""

    name: str = dataclasses.field(default="CentipedeFour", metadata=_flag(
        "env", "environment (nervenet-jax envs lists them), or several separated by commas: "
        "one policy trained on all of them in one program"))
    profile: str = dataclasses.field(default="faithful", metadata=_doc(
        "physics: faithful (RK4, MuJoCo's default solver) or fast (Euler, 4/8 iterations)"))
    max_episode_steps: int = dataclasses.field(default=1000, metadata=_doc("episode limit"))
    physics_impl: str = dataclasses.field(default="auto", metadata=_doc(
        "MJX's implementation: jax (XLA), warp (MuJoCo Warp's kernels; pip install "
        "'nervenet-jax[warp]', fast on an NVIDIA GPU) or auto (warp where it is installed "
        "and JAX runs on a GPU, else jax; a run records the one it used)"))
    task: str = dataclasses.field(default="", metadata=_doc(
        "options of the generic task of an --xml body, e.g. healthy_z=0.2:1.0,max_tilt=0.8,"
        "healthy_reward=1 (envs.TASK_OPTIONS)"))
    xml_sha256: str = dataclasses.field(default="", metadata=_doc(
        "sha256 of an --xml body's file (set by train; a changed file is refused)"))
    randomize: str = dataclasses.field(default="", metadata=_doc(
        "domain randomisation: physics scales drawn per environment at every reset, e.g. "
        "mass=0.75:1.25,gear=0.8:1.2,friction=0.5:1.5 (empty: none)"))

    @property
    def names(self) -> tuple[str, ...]:
        """The bodies trained on: one, or several (``--env A,B,C``)."""
        return tuple(x.strip() for x in self.name.split(","))

    @property
    def multi(self) -> bool:
        """Whether one policy is trained on several bodies."""
        return len(self.names) > 1

    def validate(self) -> None:
        files = [n for n in self.names if envs.is_mjcf_path(n)]
        for name in self.names:
            if envs.is_mjcf_path(name):
                envs.check_mjcf(name, self.xml_sha256 if len(files) == 1 else "")
            elif name not in envs.names():
                raise ValueError(f"--env: unknown environment {name!r}; known environments: "
                                 f"{', '.join(envs.names())}")
        if self.task and not files:
            raise ValueError("--task sets the generic task of an --xml body; the built-in "
                             "bodies have their own tasks")
        envs.parse_task(self.task)
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"--env names a body twice ({self.name}); name each once")
        _one_of("env", "profile", self.profile, envs.PROFILES)
        _one_of("env", "physics_impl", self.physics_impl, ("auto", *envs.PHYSICS_IMPLS))
        if self.physics_impl != "auto":
            envs.check_physics_impl(self.physics_impl)  # Warp installed where it is asked for
        _positive(self, "max_episode_steps")
        envs.parse_randomize(self.randomize)


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """The actor-critic (paper section 4.2) and its observation normaliser."""

    model: str = dataclasses.field(default="nervenet", metadata=_doc(
        "nervenet, treenet or mlp; for several bodies also mlp-sharing or mlp-aggregation"))
    hidden: int = dataclasses.field(default=64, metadata=_doc("node state size"))
    kind_embed: int = dataclasses.field(default=32, metadata=_doc(
        "size of the learned kind embedding inside each node state"))
    prop_steps: int = dataclasses.field(default=4, metadata=_doc("propagation steps T"))
    aggregation: str = dataclasses.field(default="mean", metadata=_doc("mean, sum or max"))
    update: str = dataclasses.field(default="gru", metadata=_doc("node update: gru or mlp"))
    output: str = dataclasses.field(default="shared", metadata=_doc(
        "output MLP: shared by every actuated node, or per_kind"))
    value: str = dataclasses.field(default="mlp", metadata=_doc(
        "value function: mlp (NerveNet-MLP), gnn (NerveNet-2) or shared (NerveNet-1)"))
    mlp_hidden: tuple[int, ...] = dataclasses.field(default=(64, 64), metadata=_doc(
        "hidden sizes of the MLPs (the MLP model, output and value heads)"))
    edge_direction: str = dataclasses.field(default="undirected", metadata=_doc(
        "message functions per edge type: undirected, directed (down and up the tree apart) "
        "or tied (directed as shared weights plus a per-direction difference)"))
    edge_types: bool = dataclasses.field(default=True, metadata=_doc(
        "one message function per edge type (the paper's section 4.2.2); --no-edge-types: one "
        "function for every edge (appendix A.4's NerveNet-1 'disable edge type')"))
    directed_kinds: tuple[str, ...] = dataclasses.field(default=(), metadata=_doc(
        "with a direction: only messages up the tree from these kinds get their own function"))
    normalize_observations: bool = dataclasses.field(default=True, metadata=_doc(
        "running mean / variance normaliser"))
    obs_norm: str = dataclasses.field(default="entry", metadata=_doc(
        "normaliser statistics per observation entry, or pooled per node kind"))
    obs_clip: float = dataclasses.field(default=5.0, metadata=_doc("clip of normalised inputs"))

    def validate(self) -> None:
        if self.model not in TRAINABLE_MODELS:
            extra = " (the random baseline is evaluated, not trained)" \
                if self.model == "random" else ""
            raise ValueError(f"--model: unknown model {self.model!r}{extra}; choose one of "
                             f"{list(TRAINABLE_MODELS)}")
        _positive(self, "hidden", "obs_clip")
        _non_negative(self, "kind_embed", "prop_steps")
        _one_of("network", "aggregation", self.aggregation, models.AGGREGATIONS)
        _one_of("network", "update", self.update, models.UPDATES)
        _one_of("network", "output", self.output, models.OUTPUT_MODES)
        _one_of("network", "value", self.value, models.VALUE_MODES)
        _one_of("network", "edge_direction", self.edge_direction, models.EDGE_DIRECTIONS)
        _one_of("network", "obs_norm", self.obs_norm, OBS_NORMS)
        if not self.mlp_hidden or min(self.mlp_hidden) <= 0:
            raise ValueError(f"--mlp-hidden needs positive sizes, got {list(self.mlp_hidden)}")
        if self.model in models.GRAPH_MODELS and self.hidden <= self.kind_embed:
            raise ValueError(f"--hidden ({self.hidden}) must exceed --kind-embed "
                             f"({self.kind_embed})")
        if self.directed_kinds and self.edge_direction == "undirected":
            raise ValueError(f"--directed-kinds {','.join(self.directed_kinds)} needs "
                             "--edge-direction directed or tied")


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """The algorithm (paper section 4.3, appendix A.1)."""

    gamma: float = dataclasses.field(default=0.99, metadata=_doc("discount"))
    gae_lambda: float = dataclasses.field(default=0.95, metadata=_doc("GAE lambda"))
    clip_eps: float = dataclasses.field(default=0.2, metadata=_doc("ratio clip"))
    value_coef: float = dataclasses.field(default=0.5, metadata=_doc("value loss weight"))
    entropy_coef: float = dataclasses.field(default=0.0, metadata=_doc("entropy bonus"))
    kl_target: float = dataclasses.field(default=0.01, metadata=_doc("target KL per update"))
    kl_coef: float = dataclasses.field(default=0.1, metadata=_doc(
        "initial KL penalty (0 with --no-adaptive-kl-coef: none)"))
    adaptive_kl_coef: bool = dataclasses.field(default=True, metadata=_doc(
        "double / halve the KL penalty around the target"))
    learning_rate: float = dataclasses.field(default=3e-4, metadata=_doc("Adam step size"))
    lr_schedule: str = dataclasses.field(default="adaptive", metadata=_doc(
        "constant, linear (to zero) or adaptive (by the KL, the original's)"))
    max_grad_norm: float = dataclasses.field(default=5.0, metadata=_doc("gradient clip"))
    normalize_advantages: bool = dataclasses.field(default=True, metadata=_doc(
        "advantages to zero mean, unit variance per minibatch"))
    reward_scale: float = dataclasses.field(default=1.0, metadata=_doc("reward multiplier"))
    num_minibatches: int = dataclasses.field(default=4, metadata=_doc("minibatches per epoch"))
    update_epochs: int = dataclasses.field(default=10, metadata=_doc("epochs per iteration"))
    value_warmup: int = dataclasses.field(default=0, metadata=_doc(
        "first iterations of a run (or resume) that fit the value function alone"))
    direction_decay: float = dataclasses.field(default=0.0, metadata=_doc(
        "tied directions only: shrink each difference by 1 - lr * decay after every step"))

    def validate(self) -> None:
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"--gamma must satisfy 0 < gamma <= 1, got {self.gamma}")
        if not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError(f"--gae-lambda must be in [0, 1], got {self.gae_lambda}")
        _positive(self, "learning_rate", "kl_target", "clip_eps", "max_grad_norm",
                  "reward_scale", "num_minibatches", "update_epochs")
        _non_negative(self, "kl_coef", "value_coef", "entropy_coef", "value_warmup",
                      "direction_decay")
        if self.kl_coef == 0.0 and self.adaptive_kl_coef:
            raise ValueError("--kl-coef 0 with an adaptive KL penalty stays 0; for no KL "
                             "penalty also pass --no-adaptive-kl-coef")
        _one_of("ppo", "lr_schedule", self.lr_schedule, LR_SCHEDULES)


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """How long, how wide, which seeds, how often to checkpoint."""

    total_steps: int = dataclasses.field(default=1_000_000, metadata=_doc(
        "env steps per seed (per body, for several)"))
    num_envs: int = dataclasses.field(default=64, metadata=_doc(
        "environments per seed (per body, for several)"))
    unroll_length: int = dataclasses.field(default=32, metadata=_doc(
        "steps per environment per iteration"))
    seeds: tuple[int, ...] = dataclasses.field(default=(0,), metadata=_doc(
        "seeds trained at once in one program"))
    checkpoint_every: int = dataclasses.field(default=0, metadata=_doc(
        "save every N iterations (0: at the end only)"))
    devices: int = dataclasses.field(default=0, metadata=_doc(
        "devices the run is split over (seeds, then each seed's envs; 0: every accelerator, "
        "1 on CPU); the same key trains the same run on any count"))

    def validate(self) -> None:
        _positive(self, "total_steps", "num_envs", "unroll_length")
        _non_negative(self, "checkpoint_every", "devices")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"--seeds needs distinct integers, got {list(self.seeds)}")

    @property
    def steps_per_iteration(self) -> int:
        return self.num_envs * self.unroll_length

    @property
    def num_iterations(self) -> int:
        return max(1, math.ceil(self.total_steps / self.steps_per_iteration))


@dataclasses.dataclass(frozen=True)
class PerfConfig:
    """Speed only: each setting gives the same results as the reference path
    (``models/nervenet.py``, ``mjx.step``) up to float rounding (``tests/test_perf.py``)."""

    layout: str = dataclasses.field(default="node", metadata=_doc(
        "node states as (N, B, H) (node) or (..., N, H) (batch)"))
    message_passing: str = dataclasses.field(default="segment", metadata=_doc(
        "segment sums over edges, or dense / senders adjacency matmuls"))
    typed_matmul: str = dataclasses.field(default="gather", metadata=_doc(
        "per-type layers as gather, select, stack or group"))
    weight_grad: str = dataclasses.field(default="dot", metadata=_doc(
        "weight gradients as one dot, or split into chunks (split-K)"))
    matmul_precision: str = dataclasses.field(default="float32", metadata=_doc(
        "network matmuls: float32, or bf16x3 / bf16x6 tensor-core splits (a GPU; float32 "
        "on a CPU)"))
    prop_loop: str = dataclasses.field(default="unroll", metadata=_doc(
        "propagation steps as a Python loop (unroll) or a lax.scan"))
    rk4_loop: str = dataclasses.field(default=envs.DEFAULT_RK4_LOOP, metadata=_doc(
        "RK4: the four stages in one loop (rolled) or mjx.step (mjx)"))
    reset_pool: int = dataclasses.field(default=0, metadata=_doc(
        "restart episodes from a pool of this many initial states drawn once per run (0: "
        "draw each afresh)"))
    batch_mode: str = dataclasses.field(default="auto", metadata=_doc(
        "batch envs by vmap or lax.map (auto: map on CPU for deep bodies)"))

    def validate(self) -> None:
        _one_of("perf", "layout", self.layout, models.LAYOUTS)
        _one_of("perf", "message_passing", self.message_passing, models.MESSAGE_PASSING)
        _one_of("perf", "typed_matmul", self.typed_matmul, models.TYPED_MATMULS)
        _one_of("perf", "weight_grad", self.weight_grad, models.WEIGHT_GRADS)
        _one_of("perf", "matmul_precision", self.matmul_precision, models.MATMUL_PRECISIONS)
        _one_of("perf", "prop_loop", self.prop_loop, models.PROP_LOOPS)
        _one_of("perf", "rk4_loop", self.rk4_loop, envs.RK4_LOOPS)
        _one_of("perf", "batch_mode", self.batch_mode, envs.wrappers.BATCH_MODES)
        _non_negative(self, "reset_pool")


BLOCKS = {"env": EnvConfig, "network": NetworkConfig, "ppo": PPOConfig, "run": RunConfig,
          "perf": PerfConfig}


def flag_name(f: dataclasses.Field) -> str:
    """The flat (flag) name of a block field: its ``flag`` metadata, else its own name."""
    return f.metadata.get("flag", f.name)


def flat_fields() -> dict[str, tuple[str, dataclasses.Field]]:
    """Flag name -> (block, field) of every field of every block."""
    return {flag_name(f): (block, f) for block, cls in BLOCKS.items()
            for f in dataclasses.fields(cls)}


def _coerce(cls: type, name: str, value: Any) -> Any:
    """JSON lists back to the tuples a field holds."""
    hint = typing.get_type_hints(cls)[name]
    if typing.get_origin(hint) is tuple and value is not None:
        return tuple(typing.get_args(hint)[0](x) for x in value)
    return value


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Every setting of a training run, in five blocks."""

    env: EnvConfig = EnvConfig()
    network: NetworkConfig = NetworkConfig()
    ppo: PPOConfig = PPOConfig()
    run: RunConfig = RunConfig()
    perf: PerfConfig = PerfConfig()

    @classmethod
    def from_flat(cls, **flat: Any) -> TrainConfig:
        """A config of the defaults with settings given by flag name (``num_envs=8``)."""
        return cls().replace(**flat)

    def replace(self, **flat: Any) -> TrainConfig:
        """This config with settings changed by flag name; ``ValueError`` for unknown names."""
        table = flat_fields()
        unknown = sorted(set(flat) - set(table))
        if unknown:
            raise ValueError(f"unknown settings {unknown}; known: {sorted(table)}")
        changes: dict[str, dict[str, Any]] = {}
        for key, value in flat.items():
            block, f = table[key]
            changes.setdefault(block, {})[f.name] = _coerce(BLOCKS[block], f.name, value)
        return dataclasses.replace(self, **{b: dataclasses.replace(getattr(self, b), **c)
                                            for b, c in changes.items()})

    def resolved(self) -> TrainConfig:
        """This config with ``physics_impl`` ``auto`` replaced by the implementation it picks
        here (``envs.pick_physics_impl``): what a run records and builds."""
        impl = envs.pick_physics_impl(self.env.physics_impl)
        return self if impl == self.env.physics_impl else self.replace(physics_impl=impl)

    def flat(self) -> dict[str, Any]:
        """Flag name -> value of every setting."""
        return {flag: getattr(getattr(self, block), f.name)
                for flag, (block, f) in flat_fields().items()}

    def to_dict(self) -> dict[str, Any]:
        return {"version": CONFIG_VERSION, **dataclasses.asdict(self)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """The config of ``to_dict`` (nested), or of a flat dict of flag names (the format of
        checkpoints written before the blocks, whose env field is ``env``)."""
        d = dict(d)
        d.pop("version", None)
        if not set(d) <= set(BLOCKS) or any(not isinstance(v, dict) for v in d.values()):
            return cls.from_flat(**d)
        blocks = {}
        for block, values in d.items():
            known = {f.name for f in dataclasses.fields(BLOCKS[block])}
            unknown = sorted(set(values) - known)
            if unknown:
                raise ValueError(f"unknown {block} settings {unknown}")
            blocks[block] = BLOCKS[block](**{k: _coerce(BLOCKS[block], k, v)
                                             for k, v in values.items()})
        return cls(**blocks)

    @property
    def steps_per_iteration(self) -> int:
        return self.run.steps_per_iteration

    @property
    def num_iterations(self) -> int:
        return self.run.num_iterations

    @property
    def minibatch_size(self) -> int:
        return self.steps_per_iteration // self.ppo.num_minibatches

    def validate(self) -> TrainConfig:
        """``ValueError`` naming the flag of the first invalid setting (before any compile);
        returns the config."""
        for block in BLOCKS:
            getattr(self, block).validate()
        if self.steps_per_iteration % self.ppo.num_minibatches:
            raise ValueError(
                f"--num-minibatches: num_envs * unroll_length = {self.steps_per_iteration} is "
                f"not divisible into {self.ppo.num_minibatches} minibatches")
        if self.ppo.value_warmup >= self.num_iterations:
            raise ValueError(f"--value-warmup must be below the run's {self.num_iterations} "
                             f"iterations, got {self.ppo.value_warmup}: raise --total-steps "
                             "or lower it")
        if self.env.multi and self.network.model in ("mlp", "mlp-bind"):
            raise ValueError(f"--model {self.network.model} drives one body; for the "
                             f"{len(self.env.names)} "
                             "bodies of --env use nervenet, treenet, mlp-sharing or "
                             "mlp-aggregation")
        if self.ppo.direction_decay and self.network.edge_direction != "tied":
            raise ValueError("--direction-decay shrinks the differences of --edge-direction "
                             f"tied (it is {self.network.edge_direction}); set one or the other")
        return self
