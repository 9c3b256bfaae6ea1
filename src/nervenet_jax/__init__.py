"""nervenet-jax: NerveNet graph policies trained end to end on MJX physics with PPO."""

from nervenet_jax.train import (
    Hyper,
    TrainConfig,
    TrainState,
    make_chunked,
    make_setup,
    make_train,
)

__all__ = ["Hyper", "TrainConfig", "TrainState", "make_chunked", "make_setup", "make_train"]
__version__ = "0.1.0"
