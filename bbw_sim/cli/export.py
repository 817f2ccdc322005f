"""``bbw-sim export``: a trial or a whole session as one ASAM MDF 4 (.mf4) or Parquet file."""

from __future__ import annotations

import argparse

from . import _options as opt
from ._types import non_empty_path


def add_parser(subparsers) -> argparse.ArgumentParser:
    ex = subparsers.add_parser("export", help="a trial or a whole session as one ASAM MDF 4 (.mf4) or Parquet file")
    ex.add_argument(
        "path",
        type=non_empty_path,
        metavar="PATH",
        help="a trial folder (trial.csv + trial.jsonl) or a session folder (e.g. logs/sub-01/ses-01)",
    )
    ex.add_argument(
        "--format",
        choices=("mf4", "parquet"),
        required=True,
        help="mf4: ASAM MDF 4 (asammdf, MDF tools); parquet: one table (pandas, polars, R)",
    )
    ex.add_argument(
        "--out",
        type=non_empty_path,
        default=None,
        metavar="FILE",
        help="the file to write (default PATH/trial.mf4 or PATH/session.parquet, ...; never overwritten)",
    )
    opt.quiet(ex)
    return ex


def run(args: argparse.Namespace) -> int:
    from bbw_sim import console
    from bbw_sim.analysis.export import export
    from bbw_sim.trial import UNITS

    done = export(
        args.path,
        args.format,
        args.out,
        units=UNITS,
        progress=lambda total: console.SessionProgress(total, 0, args.quiet),
    )
    for note in done.notes:
        console.warn(note)
    console.info(
        f"{done.kind} {args.path} -> {done.out}: {done.trials} trial(s), {done.rows} rows, {done.columns} columns"
    )
    return 0
