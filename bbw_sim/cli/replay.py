"""``bbw-sim replay``: a logged trial or session again: check it, show it, play its frames onto a bus."""

from __future__ import annotations

import argparse

from bbw_sim.errors import UserError

from . import _options as opt
from ._types import factor, non_empty_path, non_empty_text, trial_number


def add_parser(subparsers) -> argparse.ArgumentParser:
    rp = subparsers.add_parser("replay", help="run a logged trial or session again: check it, show it, play its frames")
    rp.add_argument("path", type=non_empty_path, help="a trial folder, or a session folder (sub-XX/ses-YY)")
    rp.add_argument(
        "--trial",
        type=trial_number,
        default=None,
        metavar="K",
        help="of a session: only trial K (its number in summary.csv and in its folder's name)",
    )
    rp.add_argument(
        "--check",
        action="store_true",
        help="feed the logged inputs through the core again: every column must come out exactly "
        "as logged (exit 1 naming the column and row if not)",
    )
    opt.display(
        rp, "show the trial as the subject saw it (dummy: SDL's off-screen driver)", choices=("window", "dummy", "auto")
    )
    opt.record_frames(rp, "write the display's frames as PNG files into DIR (a new or empty folder)")
    rp.add_argument(
        "--speed",
        type=factor,
        default=1.0,
        metavar="X",
        help="play at X times real speed (display and --can; default 1)",
    )
    rp.add_argument(
        "--can",
        type=non_empty_text,
        default=None,
        metavar="CONFIG",
        help="play the trial's raw frames (trial.blf) onto the bus of this rig config with their "
        "original timing, for candump or cantools monitor; MotorCommand frames are left out",
    )
    rp.add_argument(
        "--with-motor-commands",
        action="store_true",
        help="with --can: send the MotorCommand frames too (only on a virtual bus: never to a rig)",
    )
    opt.quiet(rp)
    return rp


def run(args: argparse.Namespace) -> int:
    from bbw_sim.config import load_config
    from bbw_sim.replay.check import replay

    if args.with_motor_commands and args.can is None:
        raise UserError("--with-motor-commands goes with --can CONFIG")
    show = args.display is not None or args.record_frames is not None
    return replay(
        args.path,
        args.trial,
        check=args.check,
        display=args.display,
        record_frames=args.record_frames,
        speed=args.speed,
        can_cfg=load_config(args.config_dir, None, args.can) if args.can else None,
        with_motor_commands=args.with_motor_commands,
        quiet=args.quiet,
        look_cfg=load_config(args.config_dir) if show else None,
    )
