"""``obsgym list``: the registered ids (works with the light core: no torch needed).

By default a table that fits 100 columns (id, action, scenario, sensing); ``--wide`` adds the plant,
the noise and the reference; ``--format csv`` and ``--format json`` give every field, the registered
keyword arguments included; ``--markdown`` is the table of the docs.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from typing import Any

from obsgym.registration import ENV_SPECS

__all__ = ["NAME", "SHORT", "WIDE", "add_parser", "rows", "run"]

NAME = "list"

#: Every column: (header, the field of the id's entry in the registry).
WIDE = (
    ("id", "id"), ("action", "kind"), ("scenario", "scenario"), ("plant", "plant"),
    ("sensing", "sensing"), ("noise", "noise"), ("reference", "reference"),
)  # fmt: skip

#: The columns of the default table (it fits 100 columns).
SHORT = ("id", "action", "scenario", "sensing")

#: The columns of ``--markdown`` (the table of the docs).
MARKDOWN = ("id", "plant", "sensing", "noise", "action", "reference")


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        NAME,
        help="list the registered env ids",
        description="List every registered obsgym id: a table that fits 100 columns "
        "(id, action, scenario, sensing) by default.",
    )
    p.add_argument(
        "--wide", action="store_true", help="the table: add the plant, noise and reference columns"
    )
    view = p.add_mutually_exclusive_group()
    view.add_argument(
        "--format", choices=("table", "csv", "json"), default="table",
        help="csv or json: every field of every id, registered kwargs included",
    )  # fmt: skip
    view.add_argument("--markdown", action="store_true", help="print the docs' Markdown table")
    return p


def rows() -> list[dict[str, Any]]:
    """Every registered id as a record: the columns of :data:`WIDE` and its ``kwargs``."""
    return [
        {**{head: getattr(spec, field) for head, field in WIDE}, "kwargs": dict(spec.kwargs)}
        for spec in ENV_SPECS
    ]


def _table(records: list[dict[str, Any]], columns: tuple[str, ...]) -> list[str]:
    cells = [[str(r[c]) for c in columns] for r in records]
    widths = [max(len(row[i]) for row in ([*columns], *cells)) for i in range(len(columns))]
    return [
        "  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip()
        for row in ([*columns], ["-" * w for w in widths], *cells)
    ]


def run(args: argparse.Namespace) -> int:
    records = rows()
    if args.markdown:
        print("| " + " | ".join(MARKDOWN) + " |")
        print("| " + " | ".join("---" for _ in MARKDOWN) + " |")
        for r in records:
            print("| " + " | ".join([f"`{r['id']}`", *(str(r[c]) for c in MARKDOWN[1:])]) + " |")
    elif args.format == "json":
        print(json.dumps(records, indent=2))
    elif args.format == "csv":
        writer = csv.writer(sys.stdout, lineterminator="\n")
        writer.writerow([head for head, _ in WIDE] + ["kwargs"])
        for r in records:
            kwargs = json.dumps(r["kwargs"], sort_keys=True)
            writer.writerow([r[head] for head, _ in WIDE] + [kwargs])
    else:
        columns = tuple(h for h, _ in WIDE) if args.wide else SHORT
        print("\n".join(_table(records, columns)))
    return 0
