"""``quadid compare RUN_A RUN_B``: verdicts and reached bounds of two runs side by side."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ident.errors import IdentError
from ident.modelio import read_json

from .output import emit_json


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``compare`` subcommand."""
    p = subparsers.add_parser(
        "compare",
        help="verdicts and reached bounds of two runs side by side",
        description="Compare the verdicts of two `quadid run` folders (or their run.json files), "
                    "matched by model, controller and monitor.",
    )
    p.add_argument("run_a", metavar="RUN_A", help="run folder or run.json")
    p.add_argument("run_b", metavar="RUN_B", help="run folder or run.json")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


def _verdicts(path: str) -> dict[tuple[str, str, str], dict[str, Any]]:
    file = Path(path) / "run.json" if Path(path).is_dir() else Path(path)
    doc = read_json(file, IdentError)
    try:
        return {(v["model"], v["controller"], v["monitor"]): v for v in doc["verify"]["verdicts"]}
    except (KeyError, TypeError, AttributeError) as exc:
        raise IdentError(f"{file}: not a quadid run document (no {exc})") from None


def _bounds(v: dict[str, Any] | None) -> str:
    if not v or not v.get("bounds"):
        return "-"
    return " ".join(f"{k}[{lo:+.3f},{hi:+.3f}]" for k, (lo, hi) in v["bounds"].items() if k in ("p", "q", "r"))


def run(args: argparse.Namespace) -> int:
    """Print the comparison; exit 0."""
    a, b = _verdicts(args.run_a), _verdicts(args.run_b)
    rows = []
    for key in list(a) + [k for k in b if k not in a]:
        va, vb = a.get(key), b.get(key)
        rows.append({"model": key[0], "controller": key[1], "monitor": key[2],
                     "a": None if va is None else {"verdict": va["verdict"], "bounds": va.get("bounds"),
                                                   "time_s": va.get("time_s")},
                     "b": None if vb is None else {"verdict": vb["verdict"], "bounds": vb.get("bounds"),
                                                   "time_s": vb.get("time_s")}})
    if args.json:
        emit_json({"a": args.run_a, "b": args.run_b, "rows": rows})
        return 0
    print(f"A = {args.run_a}\nB = {args.run_b}")
    for row in rows:
        va, vb = a.get((row["model"], row["controller"], row["monitor"])), \
            b.get((row["model"], row["controller"], row["monitor"]))
        print(f"{row['model']} | {row['controller']} | {row['monitor']}")
        print(f"  A: {(va or {}).get('verdict', 'absent'):<9} {_bounds(va)}")
        print(f"  B: {(vb or {}).get('verdict', 'absent'):<9} {_bounds(vb)}")
    return 0
