"""``obsgym list``: the registered ids (works with the light core: no torch needed)."""

from __future__ import annotations

import argparse
from typing import Any

from obsgym.registration import ENV_SPECS

__all__ = ["NAME", "add_parser", "run"]

NAME = "list"

HEADER = ("id", "plant", "sensing", "noise", "action", "reference")


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        NAME, help="list the registered env ids", description="List every registered obsgym id."
    )
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    return p


def run(args: argparse.Namespace) -> int:
    rows = [(s.id, s.plant, s.sensing, s.noise, s.kind, s.reference) for s in ENV_SPECS]
    if args.markdown:
        print("| " + " | ".join(HEADER) + " |")
        print("| " + " | ".join("---" for _ in HEADER) + " |")
        for row in rows:
            print("| " + " | ".join([f"`{row[0]}`", *row[1:]]) + " |")
        return 0
    widths = [max(len(str(r[i])) for r in (HEADER, *rows)) for i in range(len(HEADER))]
    for row in (HEADER, tuple("-" * w for w in widths), *rows):
        print("  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip())
    return 0
