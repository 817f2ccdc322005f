"""``bbw-sim init``: copy the default configs, scenarios and DBC into a lab folder to edit."""

from __future__ import annotations

import argparse

from ._types import non_empty_path


def add_parser(subparsers) -> argparse.ArgumentParser:
    i = subparsers.add_parser("init", help="copy the default configs, scenarios and DBC into a lab folder to edit")
    i.add_argument("folder", type=non_empty_path, help="a new (or empty) folder")
    return i


def run(args: argparse.Namespace) -> int:
    from bbw_sim import console
    from bbw_sim.config import init_lab_folder

    written = init_lab_folder(args.folder)
    d = args.folder
    console.info(f"wrote {len(written)} files into {d}: edit them, then run for example")
    console.info(
        f"  bbw-sim --config-dir {d / 'config'} --scenario {d / 'scenarios' / 'paper.yaml'} "
        f"trial --model 4 --situation emergency-wet --out runs/t1 --rig {d / 'config' / 'rig.yaml'}"
    )
    return 0
