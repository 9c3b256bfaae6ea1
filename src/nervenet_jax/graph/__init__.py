"""Agent graphs: ``from_mjcf`` (an MJCF model -> the NerveNet graph of paper section 4.1,
``agent.py``) and ``pad`` (graphs -> padded jax arrays, ``padded.py``)."""

from nervenet_jax.graph.agent import (
    EDGE_TYPES,
    NODE_TYPES,
    ROOT_KIND,
    SUPER_KIND,
    AgentGraph,
    ObsSpec,
    edge_type_id,
    from_mjcf,
    kind_of,
    load_model,
)
from nervenet_jax.graph.padded import (
    PaddedGraph,
    message_functions,
    observation_groups,
    pad,
    pad_observation,
    split_states,
    union,
    union_observation,
)

__all__ = ["EDGE_TYPES", "NODE_TYPES", "ROOT_KIND", "SUPER_KIND", "AgentGraph", "ObsSpec",
           "PaddedGraph", "edge_type_id", "from_mjcf", "kind_of", "load_model",
           "message_functions", "observation_groups", "pad", "pad_observation", "split_states",
           "union", "union_observation"]
