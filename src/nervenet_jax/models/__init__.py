"""Actor-critic networks over agent graphs: NerveNet, TreeNet, MLP and Random."""

from nervenet_jax.models.layers import MATMUL_PRECISIONS, TYPED_MATMULS, WEIGHT_GRADS
from nervenet_jax.models.networks import (
    AGGREGATIONS,
    EDGE_DIRECTIONS,
    LAYOUTS,
    MESSAGE_PASSING,
    MODELS,
    OUTPUT_MODES,
    PROP_LOOPS,
    UPDATES,
    VALUE_MODES,
    GNNSpec,
    Network,
    check_spec,
    make_network,
)
from nervenet_jax.models.transfer import TRANSFER_MODES, pad_params, transfer_params

__all__ = ["AGGREGATIONS", "EDGE_DIRECTIONS", "LAYOUTS", "MATMUL_PRECISIONS", "MESSAGE_PASSING",
           "MODELS", "OUTPUT_MODES", "PROP_LOOPS", "TRANSFER_MODES", "TYPED_MATMULS", "UPDATES",
           "VALUE_MODES", "WEIGHT_GRADS", "GNNSpec", "Network", "check_spec", "make_network",
           "pad_params", "transfer_params"]
