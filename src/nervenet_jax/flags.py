"""Command-line flags of the config: one ``--flag`` per field of every ``TrainConfig`` block,
named as the field (``--num-envs``, ``--prop-steps``; ``--env`` for ``EnvConfig.name``)."""

from __future__ import annotations

import argparse
import typing
from collections.abc import Sequence
from typing import Any

from nervenet_jax import config
from nervenet_jax.config import TrainConfig


def number(text: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if value != int(value):
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}")
    return int(value)


def _int_tuple(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers: {text!r}") from None


def _str_tuple(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


_PARSERS = {int: (number, "N"), float: (float, "X"), tuple[int, ...]: (_int_tuple, "A,B"),
            tuple[str, ...]: (_str_tuple, "A,B"), str: (str, "NAME")}


def add_config_flags(parser: argparse.ArgumentParser, only: Sequence[str] | None = None,
                     prefix: str = "", dest_prefix: str = "") -> None:
    """One ``--flag`` per config field, grouped by block (default: the embedded default's
    value); ``only`` limits them to those flag names."""
    fields = config.flat_fields()
    for block, cls in config.BLOCKS.items():
        hints = typing.get_type_hints(cls)
        names = [n for n, (b, _) in fields.items() if b == block and (only is None or n in only)]
        if not names:
            continue
        group = parser.add_argument_group(f"{block} ({cls.__name__})")
        for name in names:
            f = fields[name][1]
            flag, dest = "--" + prefix + name.replace("_", "-"), dest_prefix + name
            text = f.metadata.get("help")
            if hints[f.name] is bool:
                group.add_argument(flag, dest=dest, action=argparse.BooleanOptionalAction,
                                   default=None, help=text)
            else:
                kind, metavar = _PARSERS[hints[f.name]]
                group.add_argument(flag, dest=dest, type=kind, default=None, metavar=metavar,
                                   help=text)


def given_settings(args: argparse.Namespace, dest_prefix: str = "") -> dict[str, Any]:
    """The config settings set by flags, by flag name."""
    return {n: getattr(args, dest_prefix + n) for n in config.flat_fields()
            if getattr(args, dest_prefix + n, None) is not None}


def config_from_args(args: argparse.Namespace, base: TrainConfig) -> TrainConfig:
    """The config of the flags given, over ``base``, validated."""
    return base.replace(**given_settings(args)).validate()


def changed_settings(old: TrainConfig, new: TrainConfig) -> dict[str, tuple[Any, Any]]:
    """``name -> (old, new)`` for each setting a resumed run changes (its step budget aside)."""
    a, b = old.flat(), new.flat()
    return {k: (a[k], b[k]) for k in b if k not in ("total_steps", "seeds") and a[k] != b[k]}


def add_backend_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=["auto", "mujoco", "mjx"], default="auto",
                   help="physics of the evaluation: C MuJoCo on the host or MJX (default auto: "
                   "C MuJoCo, the faster for up to thousands of episodes on CPU and GPU "
                   "machines alike)")
