"""``bbw-sim fit``: identify a pedal feel (eq. 10 linear, eq. 8 booster) from logs; write it as a pedal.yaml feel."""

from __future__ import annotations

import argparse

from bbw_sim.errors import UserError

from . import _options as opt
from ._common import pedal_feels, refuse_existing
from ._types import non_empty_path


def add_parser(subparsers) -> argparse.ArgumentParser:
    fi = subparsers.add_parser(
        "fit",
        help="identify a pedal feel (eq. 10 linear, eq. 8 booster) from logged stroke, "
        "rate and force; write it as a pedal.yaml feel",
    )
    fi.add_argument(
        "logs",
        type=non_empty_path,
        nargs="+",
        metavar="LOG",
        help="trial folders (holding trial.csv) or CSV files with pedal_stroke_m, pedal_velocity_m_s "
        "and pedal_force_n (or pad_force_n)",
    )
    opt.feel(fi, required=True)
    fi.add_argument(
        "--out",
        type=non_empty_path,
        default=None,
        metavar="FEEL.yaml",
        help="write the fit as a pedal.yaml feel entry here (never overwritten)",
    )
    fi.add_argument("--name", default="measured", help="the feel's name in pedal.yaml (default: measured)")
    return fi


def run(args: argparse.Namespace) -> int:
    from bbw_sim import console
    from bbw_sim.analysis.fit import fit_logs

    refuse_existing(args.out, "--out")
    pedal, _, check = pedal_feels(args.config_dir)
    r = fit_logs(
        args.logs,
        args.feel,
        force=args.force,
        out=args.out,
        name=args.name,
        max_stroke_m=pedal.max_stroke_m,
        check_feels=check,
    )
    for note in r.notes:
        console.warn(note)
    console.param_table(r.feel.title, r.feel.table_rows(), r.lines())
    if r.refused is not None:
        raise UserError(r.refused)
    return 0
