"""Videos of a policy: an off-screen rollout on C MuJoCo with MuJoCo's renderer and a camera
that follows the body, written as mp4 (imageio's ffmpeg plugin) or GIF.

Rendering needs an OpenGL context: ``MUJOCO_GL=egl`` (the package's choice where no platform
is set and there is no display) works on a GPU machine and, through Mesa's software
rasteriser, on a CPU machine.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

FORMATS = (".mp4", ".gif")
CAMERAS = ("track", "side")


class Clip(NamedTuple):
    """What a render wrote: the file, its frames and size, and the episode's reward."""

    path: Path
    frames: int
    width: int
    height: int
    reward: float
    steps: int


def check_output(out: str | os.PathLike) -> Path:
    """``out`` as a path ending in .mp4 or .gif; ``ValueError`` otherwise."""
    path = Path(out)
    if path.suffix.lower() not in FORMATS:
        raise ValueError(f"--out {out}: write a .mp4 or a .gif file")
    return path


def body_span(model, root: int) -> float:
    """How far the agent's bodies reach from its root at rest (metres)."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    below = [b for b in range(model.nbody) if _descends(model, b, root)]
    return float(np.max(np.linalg.norm(data.xpos[below] - data.xpos[root], axis=1)))


def _descends(model, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return root == 0


def _camera(model, kind: str, root: int):
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = root
    cam.distance = float(np.clip(2.2 * body_span(model, root) + 1.0, 1.5, 20.0))
    if kind == "side":  # level, from the body's left
        cam.azimuth, cam.elevation = 90.0, -5.0
    else:  # from behind and above, at an angle
        cam.azimuth, cam.elevation = 135.0, -25.0
    return cam


def render_policy(policy, out: str | os.PathLike, steps: int = 300, width: int = 320,
                  height: int = 240, camera: str = "track", every: int = 1,
                  deterministic: bool = True, seed: int = 0, fps: float | None = None) -> Clip:
    """Roll ``policy`` (``evaluate.Policy``) out for up to ``steps`` env steps (the episode's
    end stops it) on C MuJoCo and write every ``every``-th frame to ``out``."""
    import imageio.v2 as imageio
    import jax
    import jax.numpy as jnp
    import mujoco

    from nervenet_jax.envs import host
    from nervenet_jax.evaluate import make_actor
    from nervenet_jax.graph.agent import root_body

    path = check_output(out)
    if camera not in CAMERAS:
        raise ValueError(f"--camera {camera}: choose one of {list(CAMERAS)}")
    if steps <= 0 or width <= 0 or height <= 0 or every <= 0:
        raise ValueError("--steps, --width, --height and --every must be positive")
    env = policy.env
    model = env.mj_model
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    sims = host.HostEnv(env, 1, threads=1)
    act = jax.jit(make_actor(policy, deterministic))
    frames, reward, done_steps = [], 0.0, 0
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as err:  # no OpenGL context on this machine
        sims.close()
        raise ValueError(f"cannot render here ({' '.join(str(err).split())}); set MUJOCO_GL "
                         "to egl or osmesa with its library installed") from None
    try:
        cam = _camera(model, camera, max(root_body(model), 1))
        k_reset, key = jax.random.split(jax.random.PRNGKey(seed))
        obs = sims.reset(k_reset[None])
        for t in range(steps):
            if t % every == 0:
                renderer.update_scene(sims.datas[0], cam)
                frames.append(renderer.render().copy())
            key, sub = jax.random.split(key)
            action = np.asarray(act(policy.params, policy.obs_stats, jnp.asarray(obs), sub))
            res = sims.step(action)
            reward += float(res.reward[0])
            done_steps = t + 1
            obs = res.obs
            if bool(res.terminated[0]):
                break
    finally:
        renderer.close()
        sims.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    rate = fps or 1.0 / (env.dt * every)
    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, frames, duration=1000.0 / rate, loop=0)
    else:
        imageio.mimsave(path, frames, fps=rate, macro_block_size=1)
    return Clip(path, len(frames), width, height, reward, done_steps)


def cmd_render(args: argparse.Namespace) -> int:
    from nervenet_jax import checkpoint, evaluate

    check_output(args.out)
    if args.checkpoint == "random":
        if not args.env:
            raise ValueError("rendering the random policy needs --env NAME")
        policy = evaluate.random_policy(args.env, args.profile, args.steps)
    else:
        ckpt = checkpoint.load(args.checkpoint, xml=args.xml)
        policy = evaluate.policy_for(ckpt, args.env, args.transfer, args.profile, args.steps)
    clip = render_policy(policy, args.out, args.steps, args.width, args.height, args.camera,
                         args.every, not args.stochastic, args.seed)
    print(f"wrote {clip.path}: {clip.frames} frames of {clip.width}x{clip.height}, "
          f"{policy.model} on {policy.env.name}, reward {clip.reward:.1f} over {clip.steps} "
          "steps")
    return 0


def add_command(sub: argparse._SubParsersAction) -> None:
    """The ``render`` command of ``nervenet-jax``."""
    from nervenet_jax.flags import number

    r = sub.add_parser("render", help="a video of a checkpoint (or 'random') on a body: mp4 "
                       "or GIF, off-screen, the camera following the body")
    r.add_argument("checkpoint", help="run directory, checkpoint directory or file, or 'random'")
    r.add_argument("--env", help="body (default: the one it was trained on); zero-shot on "
                   "another of its family")
    r.add_argument("--xml", metavar="PATH", help="the MJCF file of a checkpoint trained with "
                   "--xml")
    r.add_argument("--out", default="rollout.mp4", help="FILE.mp4 or FILE.gif")
    r.add_argument("--steps", type=number, default=1000, help="env steps (the episode's end "
                   "stops it sooner)")
    r.add_argument("--every", type=number, default=1, help="keep every N-th frame")
    r.add_argument("--width", type=number, default=320)
    r.add_argument("--height", type=number, default=240)
    r.add_argument("--camera", choices=["track", "side"], default="track")
    r.add_argument("--profile", choices=["faithful", "fast"], default="faithful")
    r.add_argument("--transfer", choices=["mlpaa", "mlpp"], help="MLP weight transfer scheme")
    r.add_argument("--stochastic", action="store_true", help="sample actions (default: the "
                   "policy mean)")
    r.add_argument("--seed", type=int, default=0)
    r.set_defaults(fn=cmd_render)
