"""``bbw-sim session``: one subject through the whole protocol (unattended, resumable)."""

from __future__ import annotations

import argparse
from pathlib import Path

from bbw_sim.errors import UserError

from . import _options as opt
from ._types import non_empty_path


def add_parser(subparsers) -> argparse.ArgumentParser:
    se = subparsers.add_parser("session", help="run one subject through the whole protocol (unattended, resumable)")
    se.add_argument("--subject", required=True, help="subject label: letters and digits (BIDS sub-<label>)")
    opt.protocol(se, "protocol file, or the packaged park2005 (the paper's sec. 4.3; default)")
    opt.rig(
        se,
        "sim: the simulated subject in simulated time (default); a rig config (a YAML, or "
        "lab, ci, ci-vcan): real time over CAN",
        default="sim",
    )
    opt.with_plant(se, "with --rig CONFIG: against the virtual plant and its simulated subject")
    opt.display(se, "real time: the subject's display (default auto)", default="auto")
    se.add_argument("--out", type=non_empty_path, default=Path("logs"), help="where sessions go (default logs/)")
    opt.seed(se, "the session's seed (its trial order and trials)")
    opt.driver(se, "the simulated subject's driver (default: the subject label's number, else its hash)", default=None)
    se.add_argument("--resume", action="store_true", help="go on with the subject's newest session where it stopped")
    opt.quiet(se)
    se.add_argument("--plot", action="store_true", help="also draw session.png (scores and depressions by model)")
    opt.log_format(
        se,
        "--rig sim: the trials' rows as trial.csv (default) or trial.parquet (exact float64; "
        "each trial's log is closed while the next one runs)",
    )
    opt.monitor(se)
    return se


def run(args: argparse.Namespace) -> int:
    from bbw_sim.config import load_config
    from bbw_sim.session.runner import run_session

    if args.with_plant and args.rig == "sim":
        raise UserError("--with-plant needs --rig CONFIG (a real-time session on a bus)")
    if args.monitor_udp is not None and args.rig == "sim":
        raise UserError("--monitor-udp needs --rig CONFIG: the monitor watches the real-time loop")
    if args.log_format != "csv" and args.rig != "sim":
        raise UserError("--log-format parquet is for --rig sim: a real-time trial logs its rows as they come, as CSV")
    cfg = load_config(args.config_dir, args.scenario, None if args.rig == "sim" else args.rig)
    return run_session(
        cfg,
        subject=args.subject,
        protocol=args.protocol,
        out=args.out,
        seed=args.seed,
        resume=args.resume,
        rig=args.rig,
        with_plant=args.with_plant,
        display=args.display,
        driver=args.driver,
        quiet=args.quiet,
        plot=args.plot,
        monitor=not args.no_monitor,
        monitor_udp=args.monitor_udp,
        rows_name=opt.rows_name(args.log_format),
    )
