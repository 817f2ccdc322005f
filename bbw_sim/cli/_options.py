"""The options several verbs have, each added in one place: the same name, type, choices and metavar
everywhere.  The help text is the verb's own where the option means something different to it (e.g.
``--rig``, which is required for ``plant`` and ``bench`` and ``sim`` by default for ``session``).
"""

from __future__ import annotations

import argparse

from . import _types as t

#: --display: the subject's display (replay has no "off": without --display it shows nothing)
DISPLAYS = ("auto", "window", "dummy", "off")
#: --log-format: how a simulated trial's rows are written: each the suffix of a rows file
#: (bbw_sim.io.triallog.ROW_WRITERS, not imported here: parsing imports no verb machinery);
#: :func:`rows_name` maps the choice to its file
ROW_FORMATS = ("csv", "parquet")

NO_PROGRESS = "no progress display"


def rig(parser: argparse.ArgumentParser, help: str, *, required: bool = False, default: str | None = None) -> None:
    parser.add_argument("--rig", type=t.non_empty_text, required=required, default=default, help=help)


def with_plant(parser: argparse.ArgumentParser, help: str) -> None:
    parser.add_argument("--with-plant", action="store_true", help=help)


def model(parser: argparse.ArgumentParser, help: str, *, required: bool = False, default: int | None = None) -> None:
    parser.add_argument("--model", type=t.model_number, required=required, default=default, help=help)


def seed(parser: argparse.ArgumentParser, help: str) -> None:
    parser.add_argument("--seed", type=t.seed, default=0, help=help)


def driver(parser: argparse.ArgumentParser, help: str, *, default: int | None = 0) -> None:
    parser.add_argument("--driver", type=t.driver_index, default=default, help=help)


def seconds(parser: argparse.ArgumentParser, help: str, *, default: float | None = None) -> None:
    parser.add_argument("--seconds", type=t.seconds, default=default, help=help)


def no_fifo(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-fifo", action="store_true", help="do not ask for SCHED_FIFO")


def display(
    parser: argparse.ArgumentParser, help: str, *, choices: tuple[str, ...] = DISPLAYS, default: str | None = None
) -> None:
    parser.add_argument("--display", choices=choices, default=default, help=help)


def record_frames(parser: argparse.ArgumentParser, help: str) -> None:
    parser.add_argument("--record-frames", type=t.non_empty_path, default=None, metavar="DIR", help=help)


def log_format(parser: argparse.ArgumentParser, help: str, *, default: str = "csv") -> None:
    """--log-format, its default the first choice (as the help shows them)."""
    choices = (default, *(f for f in ROW_FORMATS if f != default))
    parser.add_argument("--log-format", choices=choices, default=default, help=help)


def rows_name(log_format: str) -> str:
    """The rows file a --log-format choice names (its choices are the suffixes of
    bbw_sim.io.triallog.ROW_WRITERS): trial.csv or trial.parquet."""
    return f"trial.{log_format}"


def protocol(parser: argparse.ArgumentParser, help: str) -> None:
    parser.add_argument("--protocol", type=t.non_empty_text, default="park2005", help=help)


def quiet(parser: argparse.ArgumentParser, help: str = NO_PROGRESS) -> None:
    parser.add_argument("--quiet", action="store_true", help=help)


def monitor(parser: argparse.ArgumentParser) -> None:
    """--monitor-udp and --no-monitor: the live monitor of a real-time trial or session."""
    parser.add_argument(
        "--monitor-udp",
        type=t.host_port,
        default=None,
        metavar="HOST:PORT",
        help="real time: also stream the live monitor as UDP JSON to HOST:PORT (PlotJuggler's "
        "UDP Server, JSON protocol; README 'Watching a trial live')",
    )
    parser.add_argument(
        "--no-monitor",
        action="store_true",
        help="real time: no live monitor panel on the terminal (it shows when stdout is one)",
    )


def feel(parser: argparse.ArgumentParser, required: bool) -> None:
    """``fit`` and ``surface``: which feel is fitted (eq. 10 or eq. 8) and to which logged force."""
    parser.add_argument(
        "--feel",
        choices=("linear", "booster"),
        required=required,
        default=None,
        help="linear: eq. 10, F = C1 x + C2 dx/dt; booster: eq. 8 (C3 held at 1)"
        + ("" if required else "; with LOGs and no FEEL: the feel to fit and draw"),
    )
    parser.add_argument(
        "--force",
        choices=("auto", "pedal", "pad"),
        default="auto",
        help="the force fitted: pedal_force_n (the rendered feel's), pad_force_n (the rig's force "
        "sensor); auto (default): pad for real-time rig logs with a pad force, else pedal",
    )
