"""Benchmark records (the JSON files ``nervenet-jax bench`` writes): reading them, their
throughput series, and their table in ``docs/benchmarks.md``."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from nervenet_jax.bench import variant


def load_records(folder: str | Path) -> list[dict]:
    """The JSON files of ``folder`` and its subfolders (``mjx-4.2/``: another MJX's records)."""
    return [json.loads(p.read_text()) for p in sorted(Path(folder).rglob("*.json"))]


def is_record(obj: Any) -> bool:
    """Whether ``obj`` is a throughput record (of ``run`` or ``experiments/bench_env.py``)."""
    return (isinstance(obj, dict) and all(k in obj for k in ("device", "env", "num_envs"))
            and ("train_env_steps_per_s" in obj or "raw_env_steps_per_s" in obj))


def bench_records(folder: str | Path) -> list[dict]:
    """The throughput records among a folder's JSON files, sorted for the tables.

    Other JSON files there (run summaries, zero-shot tables) are skipped.
    """
    recs = [r for r in load_records(folder) if is_record(r)]
    return sorted(recs, key=lambda r: (r["device"], r.get("mujoco_mjx") or "", r["env"],
                                       r.get("model", ""),
                                       variant(r), r.get("profile", ""), r["num_envs"],
                                       r.get("seeds", 0)))


def series_label(record: dict, metric: str) -> str:
    """One line of the throughput plot.

    Training: device, env, model, seeds, network variant, profile; raw stepping: device, env,
    profile, batch mode, physics implementation (the network does not matter). A reset pool
    counts as one setting whatever its size (its size follows the batch); the MJX version ends
    the label where the record names it.
    """
    tail = (", reset pool" if record.get("reset_pool") else "") + (
        f", MJX {record['mujoco_mjx']}" if record.get("mujoco_mjx") else "")
    if metric == "raw_env_steps_per_s":
        impl = record.get("physics_impl", "jax")
        return (f"{record['device']}, {record['env']}, raw stepping, "
                f"{record.get('profile', '?')}, {record.get('batch_mode', '?')}"
                f"{', ' + impl if impl != 'jax' else ''}{tail}")
    v = variant({k: x for k, x in record.items() if k != "reset_pool"})
    return (f"{record['device']}, {record['env']}, {record.get('model', '?')} "
            f"x{record.get('seeds', 1)} seeds{', ' + v if v else ''}, "
            f"{record.get('profile', '?')}{tail}")


def throughput_series(records: Sequence[dict]) -> dict[str, tuple[list[int], list[float]]]:
    """``label -> (num_envs, env steps/s)`` for the plot of throughput against batch size.

    One line per ``series_label``; raw stepping is taken from 1-seed records only, and each
    batch size once per line (the first record).
    """
    out: dict[str, dict[int, float]] = {}
    for r in records:
        for metric in ("train_env_steps_per_s", "raw_env_steps_per_s"):
            if r.get(metric) is None or (metric == "raw_env_steps_per_s" and r.get("seeds", 1) > 1):
                continue
            out.setdefault(series_label(r, metric), {}).setdefault(int(r["num_envs"]),
                                                                   float(r[metric]))
    return {k: (sorted(v), [v[n] for n in sorted(v)]) for k, v in out.items()}


RENDER_START = "<!-- bench-records:start (nervenet-jax bench --render; do not edit by hand) -->"
RENDER_END = "<!-- bench-records:end -->"


def render_doc(doc: str, records: Sequence[dict], plot: str | None = None) -> str:
    """``doc`` with the table of ``records`` (and a link to ``plot``) between the markers.

    The markers are appended at the end of ``doc`` the first time.
    """
    body = [RENDER_START, "", f"{len(records)} records.", "", render(records), ""]
    if plot:
        body += [f"![throughput against batch size]({plot})", ""]
    body.append(RENDER_END)
    block = "\n".join(body)
    if RENDER_START in doc and RENDER_END in doc:
        head, rest = doc.split(RENDER_START, 1)
        return head + block + rest.split(RENDER_END, 1)[1]
    return doc.rstrip("\n") + "\n\n## All records\n\n" + block + "\n"


def render(records: Sequence[dict]) -> str:
    """A markdown table of records (one row each)."""
    cols = ["device", "mujoco_mjx", "env", "model", "variant", "profile", "batch_mode",
            "num_envs", "seeds", "raw_env_steps_per_s",
            "train_env_steps_per_s", "train_over_raw", "wall_ratio_vs_one_seed", "compile_s",
            "peak_memory_bytes", "note"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in records:
        cells = []
        for c in cols:
            v = variant(r) if c == "variant" else r.get(c)
            if isinstance(v, float):
                v = f"{v:,.2f}" if v < 100 else f"{v:,.0f}"
            elif isinstance(v, int) and c == "peak_memory_bytes":
                v = f"{v / 2**30:.2f} GiB"
            cells.append("" if v is None else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render_folder(records_dir: str | Path, doc: str | Path,
                  plot: str | Path | None = "docs/bench_throughput.png") -> int:
    """Render the records of ``records_dir`` into ``doc`` (and ``plot``); returns their number."""
    from nervenet_jax import plotting

    records = bench_records(records_dir)
    if not records:
        raise ValueError(f"no throughput records in {records_dir}: run 'nervenet-jax bench' "
                         "(it writes them to --out) or pass the folder that holds them")
    doc = Path(doc)
    link = None
    if plot:
        plotting.plot_throughput(throughput_series(records), plot)
        link = os.path.relpath(plot, doc.parent)
    text = doc.read_text() if doc.exists() else "# Benchmarks\n"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(render_doc(text, records, link))
    return len(records)
