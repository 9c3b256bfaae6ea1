"""Merge transfer records of other seeds of one source, run in separate processes.

Usage:
    python experiments/merge_transfer.py A/transfer.json B/transfer.json [...] --out MERGED.json \
        [--missing-seed 1]

Each record is a ``nervenet-jax transfer`` table (``--seeds K`` in each process, so that two
CPU cores fine-tune two seeds at once). The merged table is what one ``--seeds K1,K2,..`` run
writes: zero-shot rows averaged over the seeds (each seed's under ``per_seed``), fine-tuning
curves under ``finetune.curves`` with their mean under ``finetune.curve``. Records written
before tables named their seeds (no ``seeds`` key: the best checkpoint of the source) take
``--missing-seed``; say which seed that checkpoint was.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from nervenet_jax.transfer import merge_tables


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("records", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--missing-seed", type=int, default=None,
                        help="seed label of a record without 'seeds' (its best checkpoint)")
    args = parser.parse_args()
    tables = []
    for path in args.records:
        table = json.loads(path.read_text())
        if "seeds" not in table:
            if args.missing_seed is None:
                raise SystemExit(f"{path} names no seeds (an older record of the best "
                                 "checkpoint): pass --missing-seed with that checkpoint's seed")
            table["seeds"] = [args.missing_seed]
        tables.append(table)
    merged = merge_tables(tables)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(merged, indent=1))
    print(f"wrote {args.out}: seeds {merged['seeds']}, {len(merged['rows'])} rows")


if __name__ == "__main__":
    main()
