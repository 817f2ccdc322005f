"""``bbw-sim surface``: the impedance surface F(x, dx/dt) of a feel, with logged points on it (Fig. 5)."""

from __future__ import annotations

import argparse

from . import _options as opt
from ._common import pedal_feels, refuse_existing
from ._types import non_empty_path, non_empty_text


def add_parser(subparsers) -> argparse.ArgumentParser:
    su = subparsers.add_parser(
        "surface",
        help="draw the impedance surface F(x, dx/dt) of a feel, with logged points on it (the paper's Fig. 5)",
    )
    su.add_argument(
        "sources",
        type=non_empty_text,
        nargs="+",
        metavar="FEEL|LOG",
        help="a FEEL.yaml written by fit, or pedal:NAME (a feel of the pedal.yaml in use, e.g. "
        "pedal:booster); and/or LOGs, whose points are drawn (without a FEEL: fitted first, --feel)",
    )
    opt.feel(su, required=False)
    su.add_argument(
        "--out",
        type=non_empty_path,
        required=True,
        metavar="FIG.png",
        help="the figure (.png, .svg or .pdf; never overwritten)",
    )
    return su


def run(args: argparse.Namespace) -> int:
    from bbw_sim import console
    from bbw_sim.analysis.surface import draw_surface

    refuse_existing(args.out, "--out")
    pedal, path, check = pedal_feels(args.config_dir)
    r = draw_surface(
        args.sources, args.out, feel=args.feel, force=args.force, pedal=pedal, pedal_path=path, check_feels=check
    )
    for note in r.notes:
        console.warn(note)
    if r.fit is not None:
        console.param_table(r.fit.title, r.fit.table_rows(), r.fit.summary_lines())
    console.info(r.summary())
    return 0
