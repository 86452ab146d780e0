"""The command line shared by the tools that read a sweep's folder (``scenarios.breakdown``,
``scenarios.roll_tracking``): one folder argument, ``--json``, one-line errors."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from scenarios.spec import ScenarioError


def folder_tool_main(
    name: str,
    doc: str,
    argv: list[str] | None,
    rows_of: Callable[[Path], list[dict[str, Any]]],
    print_rows: Callable[[list[dict[str, Any]]], None],
) -> int:
    """Parse ``SWEEP_DIR [--json]``, compute ``rows_of(folder)``, print them with
    ``print_rows`` (and as one JSON list on the last line with ``--json``). Exit 2 with one
    line naming the folder when it is missing, unreadable or holds no rows."""
    ap = argparse.ArgumentParser(prog=f"python -m scenarios.{name}", description=doc.split("\n")[0])
    ap.add_argument("sweep_dir", type=Path)
    ap.add_argument("--json", action="store_true", help="last line: the rows as one JSON list")
    args = ap.parse_args(argv)
    if not args.sweep_dir.is_dir():
        print(f"{name}: error: {args.sweep_dir}: no such folder", file=sys.stderr)
        return 2
    try:
        rows = rows_of(args.sweep_dir)
    except (OSError, ValueError, KeyError, ScenarioError) as exc:
        print(f"{name}: error: {args.sweep_dir}: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    if not rows:
        print(f"{name}: error: {args.sweep_dir}: no runs to read", file=sys.stderr)
        return 2
    print_rows(rows)
    if args.json:
        print(json.dumps(rows))
    return 0
