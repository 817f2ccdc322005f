"""``bbw-sim plot``: draw a logged trial (trial.csv + trial.jsonl) as a PNG."""

from __future__ import annotations

import argparse

from bbw_sim.errors import UserError

from ._types import non_empty_path

#: The figure ``trial --plot`` and ``plot`` write beside a trial's log.
TRIAL_PNG = "trial.png"


def add_parser(subparsers) -> argparse.ArgumentParser:
    pt = subparsers.add_parser("plot", help="draw a logged trial (trial.csv + trial.jsonl) as a PNG")
    pt.add_argument("folder", type=non_empty_path, help="the trial's folder")
    pt.add_argument(
        "--png", type=non_empty_path, default=None, help="where to write the figure (default FOLDER/trial.png)"
    )
    return pt


def run(args: argparse.Namespace) -> int:
    from bbw_sim import console
    from bbw_sim.analysis.plots import plot_trial

    png = args.png or args.folder / TRIAL_PNG
    if png.exists() or png.is_symlink():
        raise UserError(f"{png} already exists; choose another --png")
    console.info(f"  plot: {plot_trial(args.folder, png)}")
    return 0
