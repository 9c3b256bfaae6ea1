"""Figures 5.8-5.10: what NerveNet's node states hold while a Centipede walks.

    python experiments/interpret.py checkpoints/nervenet/CentipedeSix --env CentipedeEight

For every seed of the folder: one deterministic episode on ``--env`` under ``faithful``
physics (C MuJoCo), the policy's final node states (after the last propagation step) at every
step, and the state of each leg (its hip node, the joint that swings it). One PCA is fitted to
the states of all legs of one side (one node kind) together, so those legs share one map.
Written:

- ``benchmarks/results/interpret/<set>-<Env>.json``: per seed the episode's reward, the variance
  the first two components explain, the walk period (the peak of the first component's
  spectrum, in env steps), each leg's phase (fraction of a cycle) against leg 0, the phase
  shift between neighbouring legs of one side and between the two legs of one segment, and how
  much of the 2-D map's variance lies between legs (small: the legs share their features);
  the means over seeds;
- ``docs/interpret_walk_cycle.png`` (Figure 5.8): each leg's first component against time;
- ``docs/interpret_features.png`` (Figure 5.10): the legs' states in the 2-D map, coloured by
  leg, and the trajectory density of all of them.

The figures show the ``--seed-pick`` seed (default: the folder's ``seeds.json`` default).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from nervenet_jax import checkpoint, factory
from nervenet_jax import graph as graph_lib
from nervenet_jax.envs import host
from nervenet_jax.evaluate import make_actor, policy_for
from nervenet_jax.models.nervenet import gnn_states
from nervenet_jax.ppo import normalize

OUT = Path("benchmarks/results/interpret")


def episode_states(ck: checkpoint.Checkpoint, env_name: str, steps: int, seed: int = 0
                   ) -> tuple[np.ndarray, float, list[str]]:
    """One deterministic episode of ``ck`` on ``env_name`` (C MuJoCo): the policy's final node
    states ``(T, N, H)``, the episode's return and the node names."""
    policy = policy_for(ck, env_name, profile="faithful", max_steps=steps)
    cfg = ck.config
    own = graph_lib.pad(factory.agent_graph(cfg.env.name, "nervenet"))  # the kinds it knows
    target = factory.agent_graph(env_name, "nervenet")
    padded = graph_lib.pad(target, kinds=own.kinds) if env_name != cfg.env.name else own
    act = jax.jit(make_actor(policy, deterministic=True))

    @jax.jit
    def states(obs: jax.Array) -> jax.Array:
        norm = normalize(policy.obs_stats, obs, policy.obs_clip)
        return gnn_states(policy.params["gnn"], padded, norm, cfg.network)

    sims = host.HostEnv(policy.env, 1)
    try:
        obs = sims.reset(jax.random.split(jax.random.PRNGKey(seed), 1))
        alive, ret, out = np.ones(1, bool), 0.0, []
        for _ in range(steps):
            out.append(np.asarray(states(jnp.asarray(obs)))[0])
            action = np.asarray(act(policy.params, policy.obs_stats, jnp.asarray(obs),
                                    jax.random.PRNGKey(0)))
            res = sims.step(action, alive)
            ret += float(res.reward[0])
            obs = res.obs
            if res.terminated[0]:
                break
    finally:
        sims.close()
    names = list(target.node_names)
    return np.stack(out), ret, names


def legs(names: list[str]) -> list[tuple[int, int, str]]:
    """``(leg index, node index, side)`` of every hip node, in leg order."""
    found = []
    for i, name in enumerate(names):
        for side in ("left", "right"):
            if name.startswith(f"{side}hip_"):
                found.append((int(name.split("_")[-1]), i, side))
    return sorted(found)


def pca(x: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mean of rows ``x``, its first ``k`` principal axes ``(k, H)`` and their explained
    variance ratios."""
    centre = x.mean(0)
    _, s, vt = np.linalg.svd(x - centre, full_matrices=False)
    var = s ** 2 / max(np.sum(s ** 2), 1e-12)
    return centre, vt[:k], var[:k]


def period(signal: np.ndarray, skip: int) -> float:
    """The walk period in steps: the peak of the spectrum of ``signal[skip:]`` (mean removed)."""
    x = signal[skip:] - signal[skip:].mean()
    power = np.abs(np.fft.rfft(x)) ** 2
    freqs = np.fft.rfftfreq(len(x))
    k = 1 + int(np.argmax(power[1:]))
    return float(1.0 / freqs[k])


def phase(a: np.ndarray, b: np.ndarray, per: float) -> float:
    """How far ``b`` lags ``a`` (fraction of a cycle in [0, 1)), by their cross-correlation."""
    a, b = a - a.mean(), b - b.mean()
    n = len(a)
    lags = np.arange(-int(per), int(per) + 1)
    corr = [np.dot(a[max(0, -lag):n - max(0, lag)], b[max(0, lag):n - max(0, -lag)])
            for lag in lags]
    return float((lags[int(np.argmax(corr))] / per) % 1.0)


def analyse(states: np.ndarray, names: list[str], skip: int) -> dict:
    """The numbers of one episode (see the module docstring). One PCA per side: the hips of
    one side are one node kind, so their states share one map."""
    leg_nodes = legs(names)
    t, h = states.shape[0], states.shape[-1]
    coords = np.zeros((t, len(leg_nodes), 2))
    var, between = {}, {}
    for side in ("left", "right"):
        cols = [j for j, (_, _, sd) in enumerate(leg_nodes) if sd == side]
        part = states[:, [leg_nodes[j][1] for j in cols], :]  # (T, L_side, H)
        centre, axes, var[side] = pca(part[skip:].reshape(-1, h), 2)
        coords[:, cols] = (part - centre) @ axes.T
        means = coords[skip:, cols].mean(0)  # (L_side, 2)
        between[side] = float(np.sum(means.var(0)) / max(
            np.sum(coords[skip:, cols].reshape(-1, 2).var(0)), 1e-12))
    first = coords[..., 0]
    n_legs = len(leg_nodes)
    per = float(np.median([period(first[:, j], skip) for j in range(n_legs)]))
    # phases within a side only: each side has its own map, so PC 1 of the two differ
    phases = [phase(first[skip:, j % 2], first[skip:, j], per) for j in range(n_legs)]
    same_side = [phase(first[skip:, j], first[skip:, j + 2], per) for j in range(n_legs - 2)]
    return {"legs": [names[i] for _, i, _ in leg_nodes],
            "explained_variance": {k: v.tolist() for k, v in var.items()},
            "period_steps": per, "phase_vs_front_leg": phases, "phase_same_side": same_side,
            "between_leg_variance": between, "coords": coords}


def circular_mean(x: list[float]) -> float:
    """The mean of phases (fractions of a cycle) on the circle, in [0, 1)."""
    ang = 2 * np.pi * np.asarray(x)
    return float((np.angle(np.mean(np.exp(1j * ang))) / (2 * np.pi)) % 1.0)


def plot(result: dict, title: str, out_cycle: Path, out_features: Path, skip: int,
         window: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    coords, names = result["coords"], result["legs"]
    n_legs = coords.shape[1]
    colours = plt.cm.tab10(np.arange(n_legs) % 10)
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    span = np.arange(skip, min(skip + window, coords.shape[0]))
    for side, ax in zip(("left", "right"), axes):
        for j, name in enumerate(names):
            if name.startswith(side):
                ax.plot(span, coords[span, j, 0], color=colours[j], label=name)
        ax.set_ylabel(f"{side} hips: PC 1")
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1].set_xlabel("env step")
    fig.suptitle(f"{title}: walk cycle, period {result['period_steps']:.1f} steps")
    fig.tight_layout()
    fig.savefig(out_cycle, dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for j, name in enumerate(names):
        axes[0].hist(coords[skip:, j, 0], bins=40, histtype="step", color=colours[j],
                     label=name)
        axes[1].scatter(coords[skip:, j, 0], coords[skip:, j, 1], s=2, color=colours[j],
                        label=name)
    axes[0].set_title("1-D PCA of each leg's state")
    axes[0].set_xlabel("PC 1")
    axes[1].set_title("2-D PCA (one per side), coloured by leg")
    axes[1].set_xlabel("PC 1")
    axes[1].set_ylabel("PC 2")
    axes[1].legend(markerscale=4, fontsize=7)
    left = [j for j, name in enumerate(names) if name.startswith("left")]
    pts = coords[skip:, left].reshape(-1, 2)
    axes[2].hist2d(pts[:, 0], pts[:, 1], bins=60, cmap="magma")
    axes[2].set_title("trajectory density, left hips")
    axes[2].set_xlabel("PC 1")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out_features, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folder", type=Path, help="folder of seed<k>/ NerveNet checkpoints")
    p.add_argument("--env", default="CentipedeEight", help="body to walk (zero-shot allowed)")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--skip", type=int, default=100, help="steps left out as the start-up")
    p.add_argument("--window", type=int, default=120, help="steps drawn in the walk cycle")
    p.add_argument("--seed-pick", type=int, default=None, help="seed drawn in the figures")
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--docs", type=Path, default=Path("docs"))
    args = p.parse_args()
    seeds = checkpoint.load_seeds(args.folder)
    pick = args.seed_pick
    if pick is None:
        meta = args.folder / "seeds.json"
        pick = json.loads(meta.read_text()).get("default") if meta.is_file() else None
        pick = pick if pick in seeds else next(iter(seeds))
    rows, figures = {}, None
    for s, ck in seeds.items():
        if ck.config.network.model != "nervenet":
            raise SystemExit(f"{args.folder}: seed {s} is {ck.config.network.model}; the node "
                             "states are NerveNet's")
        states, ret, names = episode_states(ck, args.env, args.steps)
        res = analyse(states, names, args.skip)
        print(f"seed {s}: return {ret:.1f}, period {res['period_steps']:.1f} steps, "
              f"between-leg variance {res['between_leg_variance']}", file=sys.stderr)
        if s == pick:
            figures = res
        rows[str(s)] = {k: v for k, v in res.items() if k != "coords"} | {
            "episode_return": ret, "episode_steps": int(states.shape[0])}
    first = next(iter(seeds.values()))
    rec = {"folder": str(args.folder), "source_env": first.config.env.name, "env": args.env,
           "profile": "faithful", "backend": "mujoco", "deterministic": True,
           "steps": args.steps, "skip": args.skip, "node": "hip (per leg)", "pick": pick,
           "seeds": rows,
           "mean": {"episode_return": float(np.mean([r["episode_return"] for r in rows.values()])),
                    "period_steps": float(np.mean([r["period_steps"] for r in rows.values()])),
                    "between_leg_variance": {side: float(np.mean(
                        [r["between_leg_variance"][side] for r in rows.values()]))
                        for side in ("left", "right")},
                    "explained_variance": {side: np.mean(
                        [r["explained_variance"][side] for r in rows.values()], 0).tolist()
                        for side in ("left", "right")},
                    "phase_same_side": circular_mean(
                        [x for r in rows.values() for x in r["phase_same_side"]])}}
    args.out.mkdir(parents=True, exist_ok=True)
    name = f"{args.folder.parent.name}-{args.folder.name}-on-{args.env}.json"
    (args.out / name).write_text(json.dumps(rec, indent=1))
    title = (f"NerveNet {first.config.env.name} seed {pick} on {args.env}"
             + (" (zero-shot)" if args.env != first.config.env.name else ""))
    plot(figures, title, args.docs / "interpret_walk_cycle.png",
         args.docs / "interpret_features.png", args.skip, args.window)
    print(json.dumps(rec["mean"], indent=1))


if __name__ == "__main__":
    main()
