"""Zero-shot and fine-tuned structure transfer of a checkpoint (paper section 5.2)."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax

from nervenet_jax import checkpoint, evaluate
from nervenet_jax.ppo import init_stats
from nervenet_jax.train import make_setup, make_train


def zero_shot(ckpt: checkpoint.Checkpoint, target: str, scheme: str | None, episodes: int,
              seed: int, profile: str, max_steps: int, backend: str = "auto") -> dict[str, Any]:
    """The checkpoint's policy on ``target`` without further training, over ``episodes``."""
    policy = evaluate.policy_for(ckpt, target, scheme, profile, max_steps)
    return evaluate.evaluate(policy, episodes, seed=seed, backend=backend)


# The fields a fine-tuning run may change; the network's own shape comes from the checkpoint.
FINETUNE_FIELDS = ("num_envs", "unroll_length", "num_minibatches", "update_epochs", "gamma",
                   "gae_lambda", "clip_eps", "entropy_coef", "kl_target", "learning_rate",
                   "lr_schedule", "profile", "max_episode_steps", "batch_mode",
                   "checkpoint_every")


def finetune(ckpt: checkpoint.Checkpoint, target: str, scheme: str | None, steps: int,
             seed: int, out: Path | None, overrides: dict[str, Any] | None = None,
             scratch: bool = False) -> dict[str, Any]:
    """Continue PPO on ``target`` from the transferred weights; returns its learning curve.

    ``overrides`` changes training fields of the checkpoint's config (``FINETUNE_FIELDS``);
    ``scratch`` also trains the same program from a fresh initialisation (``scratch_curve``),
    the baseline of the paper's fine-tuning figures.
    """
    bad = sorted(set(overrides or {}) - set(FINETUNE_FIELDS))
    if bad:
        raise ValueError(f"fine-tuning cannot change {bad} (the network comes from the "
                         f"checkpoint); allowed: {list(FINETUNE_FIELDS)}")
    cfg = dataclasses.replace(ckpt.config, env=target, total_steps=steps, **(overrides or {}))
    policy = evaluate.policy_for(ckpt, target, scheme, cfg.profile, cfg.max_episode_steps)
    setup = make_setup(cfg)
    rows: list[dict] = []
    train = jax.jit(make_train(cfg, lambda run, it, m: rows.append(dict(m, iteration=it)),
                               setup))
    key = jax.random.PRNGKey(seed)
    state, _ = train(key, None, (policy.params, policy.obs_stats))
    result = {"curve": _curve(rows)}
    if out is not None:
        checkpoint.save(out, cfg, state.params, state.obs_stats, graph=setup.graph.to_dict(),
                        source=ckpt.config.env)
        (out / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    if scratch:  # same shapes, so the compiled program is reused
        rows.clear()
        fresh = (setup.network.init(jax.random.fold_in(key, 1)),
                 init_stats(setup.padded.observation_size))
        jax.block_until_ready(train(key, None, fresh)[0].params)
        result["scratch_curve"] = _curve(rows)
    return result


def _curve(rows: list[dict]) -> list[tuple[float, float | None]]:
    return [(r["env_steps"], None if math.isnan(r["episode_return"]) else r["episode_return"])
            for r in rows]


def run(source: str, targets: Sequence[str], models: str | None = None, episodes: int = 100,
        finetune_steps: int = 0, out: str | None = None, seed: int = 0,
        profile: str = "faithful", max_steps: int = 1000, backend: str = "auto",
        finetune_overrides: dict[str, Any] | None = None,
        scratch: bool = False) -> dict[str, Any]:
    """Zero-shot rows (and fine-tuning curves) from checkpoint ``source`` to each target."""
    ckpt = checkpoint.load(source)
    model = ckpt.config.model
    schemes: list[str | None]
    if model == "mlp":
        schemes = [s for s in (models or "mlpaa,mlpp").split(",") if s]
    else:
        schemes = [None]
    table: dict[str, Any] = {"source": ckpt.config.env, "model": model, "profile": profile,
                             "episodes": episodes, "rows": []}
    for target in targets:
        for scheme in schemes:
            row = {"target": target, "scheme": scheme or model,
                   **zero_shot(ckpt, target, scheme, episodes, seed, profile, max_steps,
                               backend)}
            if finetune_steps > 0:
                sub = Path(out) / f"finetune-{target}-{scheme or model}" if out else None
                row["finetune"] = finetune(ckpt, target, scheme, finetune_steps, seed, sub,
                                           finetune_overrides, scratch)
            table["rows"].append(row)
        rand = evaluate.evaluate(evaluate.random_policy(target, profile, max_steps), episodes,
                                 seed=seed, backend=backend)
        table["rows"].append({"target": target, "scheme": "random", **rand})
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "transfer.json").write_text(json.dumps(table, indent=1))
    return table
