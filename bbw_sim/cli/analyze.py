"""``bbw-sim analyze``: sessions into Table 1, Figures 12-14 and report.html."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._types import non_empty_path


def add_parser(subparsers) -> argparse.ArgumentParser:
    an = subparsers.add_parser("analyze", help="sessions into Table 1, Figures 12-14 and report.html")
    an.add_argument(
        "sessions", type=non_empty_path, nargs="+", help="session folders, or folders holding them (e.g. logs/)"
    )
    an.add_argument(
        "--out", type=non_empty_path, default=Path("analysis"), help="a new folder for the results (default analysis/)"
    )
    return an


def run(args: argparse.Namespace) -> int:
    from bbw_sim import console
    from bbw_sim.analysis.sessions import analyze

    out, a = analyze(args.sessions, args.out)
    for p in a.problems:
        console.warn(f"not read: {p}")
    console.info(
        f"{len(a.sessions)} session(s), {len(a.trials)} experiment trials -> {out}: table1.csv, "
        f"table1.md, fig12-14 PNGs, report.html"
    )
    return 0
