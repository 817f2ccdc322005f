"""``bbw-sim bench``: the real-time loop against the plant, back-to-back trials, and its timing figures."""

from __future__ import annotations

import argparse

from . import _options as opt
from ._common import refuse_existing
from ._types import non_empty_path


def add_parser(subparsers) -> argparse.ArgumentParser:
    b = subparsers.add_parser("bench", help="run the loop against the plant and print timing figures")
    opt.rig(b, "rig config (a rig YAML, or ci / ci-vcan)", required=True)
    opt.with_plant(b, "start the virtual plant process too")
    opt.seconds(b, "how long to run (default 10)", default=10.0)
    opt.model(b, "brake model (default 2: ABS with vibration)", default=2)
    b.add_argument("--situation", default="emergency-dry", help="situation of the back-to-back trials")
    b.add_argument("--no-display", action="store_true", help="run without the display process")
    opt.no_fifo(b)
    b.add_argument(
        "--out", type=non_empty_path, default=None, help="keep the bench's logs here (default: a temp folder)"
    )
    b.add_argument("--json", type=non_empty_path, default=None, help="also write the figures as JSON here")
    return b


def run(args: argparse.Namespace) -> int:
    from bbw_sim.bench.realtime import run_bench
    from bbw_sim.config import load_config

    refuse_existing(args.json, "--json")
    cfg = load_config(args.config_dir, args.scenario, args.rig)
    return run_bench(
        cfg,
        model=args.model,
        situation=args.situation,
        seconds=args.seconds,
        with_plant=args.with_plant,
        display_on=not args.no_display,
        fifo=not args.no_fifo,
        out=args.out,
        json_path=args.json,
    )
