"""Robustness to perturbed bodies (paper section 5.4, Table 5.3): a checkpoint's reward on
heavier or lighter bodies and with stronger or weaker motors, each divided by its reward on
the unperturbed body."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence

import numpy as np

from nervenet_jax import checkpoint, evaluate
from nervenet_jax.checkpoint import Checkpoint
from nervenet_jax.flags import add_backend_flag, number

# The paper's sweep: mass x0.95 .. x0.75 (the release's density files), strength x1.25 .. x2.25
PAPER_FACTORS = {"mass": (0.95, 0.90, 0.85, 0.80, 0.75),
                 "strength": (1.25, 1.50, 1.75, 2.00, 2.25)}
# the ``envs.Perturb`` field each sweep scales
FIELDS = {"mass": "mass", "strength": "gear", "friction": "friction", "limb": "limb"}


def parse_factors(text: str) -> dict[str, tuple[float, ...]]:
    """``"mass=0.9,0.8;strength=1.5"`` as ``{"mass": (0.9, 0.8), "strength": (1.5,)}``;
    ``ValueError`` for an unknown sweep, an empty list or a scale that is not positive."""
    out: dict[str, tuple[float, ...]] = {}
    for part in (p.strip() for p in text.split(";") if p.strip()):
        name, _, values = part.partition("=")
        name = name.strip()
        if name not in FIELDS:
            raise ValueError(f"--factors: unknown sweep {name!r}; choose from {list(FIELDS)}")
        try:
            scales = tuple(float(v) for v in values.split(",") if v.strip())
        except ValueError:
            raise ValueError(f"--factors: {part!r} needs comma-separated numbers") from None
        if not scales or min(scales) <= 0:
            raise ValueError(f"--factors: {part!r} needs positive scales")
        out[name] = scales
    if not out:
        raise ValueError("--factors: give at least one sweep, e.g. 'mass=0.9,0.8'")
    return out


def sweep(ckpt: Checkpoint, env_name: str | None = None,
          factors: dict[str, Sequence[float]] | None = None, episodes: int = 100,
          seed: int = 0, profile: str = "faithful", transfer: str | None = None,
          backend: str = "auto", progress: Callable[[str], None] | None = None) -> dict:
    """The base reward, then per sweep the perturbed / base reward of every factor, and its
    mean over the factors (``<sweep>_mean``); the same episodes' start states for every cell."""
    factors = dict(factors or PAPER_FACTORS)
    say = progress or (lambda _: None)

    def reward(perturb: dict | None) -> float:
        policy = evaluate.policy_for(ckpt, env_name, transfer, profile, perturb=perturb)
        return float(evaluate.evaluate(policy, episodes, seed=seed,
                                       backend=backend)["reward_mean"])

    env_name = env_name or ckpt.config.env.name
    base = reward(None)
    say(f"{env_name} unperturbed: reward {base:.1f} over {episodes} episodes")
    out: dict = {"env": env_name, "model": ckpt.config.network.model, "episodes": episodes,
                 "profile": profile, "base_reward": base, "factors": factors}
    for name, scales in factors.items():
        ratios = []
        for scale in scales:
            r = reward({FIELDS[name]: scale})
            ratios.append(r / base if base else float("nan"))
            say(f"{env_name} {name} x{scale:g}: reward {r:.1f}, ratio {ratios[-1]:.3f}")
        out[name] = ratios
        out[f"{name}_mean"] = float(np.mean(ratios))
    return out


def cmd_robustness(args: argparse.Namespace) -> int:
    factors = parse_factors(args.factors) if args.factors else None
    if args.episodes <= 0:
        raise ValueError(f"--episodes must be positive, got {args.episodes}")
    result = sweep(checkpoint.load(args.checkpoint), args.env, factors,
                              args.episodes, args.seed, args.profile, args.transfer,
                              args.backend, lambda line: print(f"[robustness] {line}",
                                                               file=sys.stderr, flush=True))
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{result['model']} on {result['env']}: base reward {result['base_reward']:.1f} "
          f"({result['episodes']} episodes, {result['profile']} physics)")
    for name in result["factors"]:
        cells = ", ".join(f"x{f:g} {r:.1%}" for f, r in zip(result["factors"][name],
                                                              result[name], strict=True))
        print(f"  {name}: {cells}; mean {result[name + '_mean']:.1%}")
    return 0


def add_command(sub: argparse._SubParsersAction) -> None:
    """The ``robustness`` command of ``nervenet-jax``."""
    rb = sub.add_parser("robustness", help="reward on perturbed bodies (mass, strength) over "
                        "the unperturbed reward (paper Table 5.3)")
    rb.add_argument("checkpoint", help="run directory, checkpoint directory or file")
    rb.add_argument("--env", help="environment (default: the one it was trained on)")
    rb.add_argument("--episodes", type=number, default=100)
    rb.add_argument("--factors", help="other sweeps, e.g. 'mass=0.9,0.8;strength=1.5;"
                    "friction=0.5;limb=1.2' (limb: leg length; default: the paper's mass "
                    "x0.95..0.75, strength x1.25..2.25)")
    rb.add_argument("--profile", choices=["faithful", "fast"], default="faithful")
    rb.add_argument("--transfer", choices=["mlpaa", "mlpp"], help="MLP weight transfer scheme")
    rb.add_argument("--seed", type=int, default=0)
    add_backend_flag(rb)
    rb.add_argument("--json", action="store_true", help="print one JSON object")
    rb.set_defaults(fn=cmd_robustness)
