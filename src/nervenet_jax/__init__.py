"""nervenet-jax: NerveNet graph policies trained end to end on MJX physics with PPO."""

from nervenet_jax.config import (
    EnvConfig,
    NetworkConfig,
    PerfConfig,
    PPOConfig,
    RunConfig,
    TrainConfig,
)
from nervenet_jax.factory import make_setup
from nervenet_jax.train import Hyper, TrainState, make_chunked, make_train

__all__ = ["EnvConfig", "Hyper", "NetworkConfig", "PPOConfig", "PerfConfig", "RunConfig",
           "TrainConfig", "TrainState", "make_chunked", "make_setup", "make_train"]
__version__ = "0.2.0"
