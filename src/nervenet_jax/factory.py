"""What a config builds: the agent graphs, the network, the optimiser and, for training, the
batched MJX envs (one per body). Graphs and network come from the C MuJoCo models alone, so
loading or evaluating a checkpoint builds no MJX env and no trainer."""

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


def agent_graphs(config: TrainConfig) -> tuple[graph_lib.AgentGraph, ...]:
    """The graph of each body the config trains on."""
    return tuple(agent_graph(n, config.network.model) for n in config.env.names)


def padded_graph(config: TrainConfig,
                 graphs: tuple[graph_lib.AgentGraph, ...] | None = None
                 ) -> graph_lib.PaddedGraph:
    """The config's bodies padded for its network: one graph, or several padded alike (a
    leading axis of bodies) over the union of their node kinds."""
    graphs = graphs or agent_graphs(config)
    return graph_lib.pad(graphs if config.env.multi else graphs[0])


def network(config: TrainConfig, padded: graph_lib.PaddedGraph) -> models.Network:
    """The config's actor-critic over ``padded``, computed as its ``perf`` block says."""
    return models.make_network(config.network.model, padded, config.network, config.perf)


def optimizer(config: TrainConfig) -> optax.GradientTransformation:
    return make_optimizer(config.ppo.max_grad_norm, config.ppo.learning_rate)


@dataclasses.dataclass(frozen=True, eq=False)
class Setup:
    """Everything static a training program closes over: per body its env, graph and batched
    env; the padded graph (of all bodies) and the network."""

    config: TrainConfig
    envs: tuple[envs.MjxEnv, ...]
    graphs: tuple[graph_lib.AgentGraph, ...]
    padded: graph_lib.PaddedGraph
    network: models.Network
    batcheds: tuple[envs.Batched, ...]

    @property
    def multi(self) -> bool:
        return len(self.envs) > 1

    @property
    def env(self) -> envs.MjxEnv:
        """The (first) body's env."""
        return self.envs[0]

    @property
    def graph(self) -> graph_lib.AgentGraph:
        return self.graphs[0]

    @property
    def batched(self) -> envs.Batched:
        return self.batcheds[0]


def make_setup(config: TrainConfig) -> Setup:
    """Validate ``config``; build its MJX envs, graphs and network (``physics_impl`` ``auto``
    resolved here, ``TrainConfig.resolved``)."""
    config.validate()
    config = config.resolved()
    e = config.env
    made = tuple(envs.make(n, profile=e.profile, max_steps=e.max_episode_steps,
                           rk4_loop=config.perf.rk4_loop, randomize=e.randomize,
                           physics_impl=e.physics_impl,
                           task=e.task if envs.is_mjcf_path(n) else "")
                 for n in e.names)
    graphs = tuple(env.graph if config.network.model != "treenet"
                   else agent_graph(env.name, "treenet") for env in made)
    padded = padded_graph(config, graphs)
    # vmapped seeds step in one Warp call: its shared contact buffer is sized for all of them
    batcheds = tuple(envs.Batched(envs.AutoReset(env), config.perf.batch_mode,
                                  runs=len(config.run.seeds)) for env in made)
    return Setup(config, made, graphs, padded, network(config, padded), batcheds)
