"""What a config builds: the agent graph, the network, the optimiser and, for training, the
batched MJX env. Graph and network come from the C MuJoCo model alone, so loading or
evaluating a checkpoint builds no MJX env and no trainer."""

from __future__ import annotations

import dataclasses

import optax

from nervenet_jax import envs, models
from nervenet_jax import graph as graph_lib
from nervenet_jax.config import TrainConfig
from nervenet_jax.ppo import make_optimizer


def agent_graph(env_name: str, model: str) -> graph_lib.AgentGraph:
    """The graph a ``model`` sees of ``env_name`` (the star graph for TreeNet)."""
    return envs.agent_graph(env_name, star=model == "treenet")


def network(config: TrainConfig, padded: graph_lib.PaddedGraph) -> models.Network:
    """The config's actor-critic over ``padded``, computed as its ``perf`` block says."""
    return models.make_network(config.network.model, padded, config.network, config.perf)


def optimizer(config: TrainConfig) -> optax.GradientTransformation:
    return make_optimizer(config.ppo.max_grad_norm, config.ppo.learning_rate)


@dataclasses.dataclass(frozen=True, eq=False)
class Setup:
    """Everything static a training program closes over: env, graph and network."""

    config: TrainConfig
    env: envs.MjxEnv
    graph: graph_lib.AgentGraph
    padded: graph_lib.PaddedGraph
    network: models.Network
    batched: envs.Batched


def make_setup(config: TrainConfig) -> Setup:
    """Validate ``config``; build its MJX env, graph and network."""
    config.validate()
    e = config.env
    env = envs.make(e.name, profile=e.profile, max_steps=e.max_episode_steps,
                    rk4_loop=config.perf.rk4_loop)
    graph = agent_graph(e.name, config.network.model)
    padded = graph_lib.pad(graph)
    batched = envs.Batched(envs.AutoReset(env), config.perf.batch_mode)
    return Setup(config, env, graph, padded, network(config, padded), batched)
