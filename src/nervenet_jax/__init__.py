"""nervenet-jax: NerveNet graph policies trained end to end on MJX physics with PPO."""

import os

# MuJoCo picks its OpenGL platform when it is first imported; without a display its default
# (GLFW) cannot render, so off-screen rendering (``nervenet-jax render``) uses EGL unless the
# user chose a platform.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"


from nervenet_jax.config import (  # noqa: E402
    EnvConfig,
    NetworkConfig,
    PerfConfig,
    PPOConfig,
    RunConfig,
    TrainConfig,
)
from nervenet_jax.factory import make_setup  # noqa: E402
from nervenet_jax.train import Hyper, TrainState, make_chunked, make_train  # noqa: E402

__all__ = ["EnvConfig", "Hyper", "NetworkConfig", "PPOConfig", "PerfConfig", "RunConfig",
           "TrainConfig", "TrainState", "make_chunked", "make_setup", "make_train"]
__version__ = "0.2.0"
