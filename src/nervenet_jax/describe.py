"""The commands that describe the bodies: ``graph`` (an agent graph), ``envs`` (the
environments), ``assets`` (the generated MJCF files)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nervenet_jax import envs


def cmd_graph(args: argparse.Namespace) -> int:
    from nervenet_jax import graph as graph_lib

    known = envs.names()
    if args.source in known or (envs.is_mjcf_path(args.source) and Path(args.source).is_file()):
        # the graph a run sees: a body's own observation layout, an --xml file's generic one
        g = envs.agent_graph(args.source, star=args.star)
    elif Path(args.source).exists() or args.source.lstrip().startswith("<"):
        g = graph_lib.from_mjcf(args.source, graph_lib.ObsSpec(), star=args.star)
    else:
        raise ValueError(f"{args.source!r} is neither a known environment nor an MJCF file; "
                         f"known environments: {', '.join(known)}")
    if args.json:
        print(json.dumps(g.to_dict()))
    else:
        print(f"{g.name}: {g.num_nodes} nodes, {g.num_edges // 2} undirected edges, "
              f"observation {g.observation_size}, actions {g.action_size}")
        print(f"kinds: {', '.join(g.kinds)}")
        for i, (n, t, k, o) in enumerate(zip(g.node_names, g.node_types, g.node_kinds,
                                             g.node_obs)):
            acts = [a for a, node in enumerate(g.actuated_nodes) if node == i]
            print(f"  {i:3d} {n:<22} {t:<5} kind={k:<12} obs={len(o):<3} actuators={acts}")
        print("edges: " + " ".join(f"{g.node_names[s]}-{g.node_names[r]}"
                                   for s, r in g.edges if s < r))
    if args.plot:
        from nervenet_jax.plotting import plot_graph

        print(f"wrote {plot_graph(g, args.plot)}", file=sys.stderr if args.json else sys.stdout)
    return 0


def _model_of(name: str):
    import mujoco

    from nervenet_jax import assets

    return mujoco.MjModel.from_xml_string(assets.all_models()[name])


def cmd_envs(args: argparse.Namespace) -> int:
    from nervenet_jax.envs import gym as gym_tasks

    rows = []
    for name in envs.names():
        m = gym_tasks.load(name) if envs.family(name) == "Gym" else _model_of(name)
        rows.append({"name": name, "family": envs.family(name), "observation_size":
                     envs.agent_graph(name).observation_size, "action_size": int(m.nu),
                     "bodies": int(m.nbody)})
    if args.json:
        print(json.dumps(rows))
    else:
        print(f"{'environment':<22}{'obs':>6}{'act':>6}{'bodies':>8}")
        for r in rows:
            print(f"{r['name']:<22}{r['observation_size']:>6}{r['action_size']:>6}"
                  f"{r['bodies']:>8}")
    return 0


def cmd_assets(args: argparse.Namespace) -> int:
    from nervenet_jax.assets import write_assets

    paths = write_assets(args.out)
    print(f"wrote {len(paths)} models to {args.out}")
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """``graph``, ``envs`` and ``assets`` on the ``nervenet-jax`` sub-command parser."""
    g = sub.add_parser("graph", help="the agent graph of an environment or an MJCF file")
    g.add_argument("source", metavar="NAME_OR_XML")
    g.add_argument("--json", action="store_true")
    g.add_argument("--plot", metavar="OUT.png")
    g.add_argument("--star", action="store_true", help="the TreeNet star graph")
    g.set_defaults(fn=cmd_graph)

    en = sub.add_parser("envs", help="list the environments")
    en.add_argument("--json", action="store_true")
    en.set_defaults(fn=cmd_envs)

    a = sub.add_parser("assets", help="write the generated MJCF models")
    a.add_argument("--out", default="assets/mjcf")
    a.set_defaults(fn=cmd_assets)
