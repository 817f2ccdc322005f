"""Command line: ``bbw-sim trial | plot | plant | bench | init``.

Each verb parses its arguments and calls one function of one module; the
output is :mod:`bbw_sim.console`'s.  Every error a user can cause ends in one
line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path
from typing import NoReturn, Sequence

from . import __version__
from .errors import EXIT_USER_ERROR, UserError


#: The figure ``trial --plot`` and ``plot`` write beside a trial's log.
TRIAL_PNG = "trial.png"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2 (argparse prints usage too)
        self.exit(EXIT_USER_ERROR, f"{self.prog}: error: {message}\n")


#: A whole number as typed on a command line: ASCII digits only (no sign, space, underscore
#: or other script's digits, all of which Python's int() would take).
_ASCII_DIGITS = re.compile(r"[0-9]+")
#: A plain decimal number of seconds: ASCII digits, an optional fraction and exponent.
_DECIMAL = re.compile(r"(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")


def _seed(text: str) -> int:
    if not _ASCII_DIGITS.fullmatch(text):
        raise argparse.ArgumentTypeError(f"bad seed {text!r}: a seed is an integer from 0 to 2^63-1 "
                                         f"(ASCII digits only)")
    v = int(text, 10)
    if not 0 <= v < 2**63:
        raise argparse.ArgumentTypeError(f"bad seed {v}: a seed is an integer from 0 to 2^63-1")
    return v


def _driver(text: str) -> int:
    from .trial.spec import MAX_DRIVER_INDEX

    if not _ASCII_DIGITS.fullmatch(text) or int(text, 10) > MAX_DRIVER_INDEX:
        raise argparse.ArgumentTypeError(f"bad driver {text!r}: simulated drivers are numbered 0 to {MAX_DRIVER_INDEX}")
    return int(text, 10)


def _model(text: str) -> int:
    if not _ASCII_DIGITS.fullmatch(text):
        raise argparse.ArgumentTypeError(f"unknown model {text!r}: models are numbered 1 to 5")
    return int(text, 10)


def _factor(text: str) -> float:
    """A positive, finite decimal factor (``--speed 2``, ``--speed 0.5``)."""
    v = float(text) if _DECIMAL.fullmatch(text) else math.nan
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"bad factor {text!r}: a positive number, e.g. 2 or 0.5")
    return v


def _trial_number(text: str) -> int:
    if not _ASCII_DIGITS.fullmatch(text):
        raise argparse.ArgumentTypeError(f"bad trial number {text!r}: a whole number, as in summary.csv")
    return int(text, 10)


def _seconds(text: str) -> float:
    """A duration: a positive, finite decimal number of seconds."""
    v = float(text) if _DECIMAL.fullmatch(text) else math.nan
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"bad duration {text!r}: a positive number of seconds, e.g. 10 or 2.5")
    return v


#: HOST:PORT, the host a name, an IPv4 address or an IPv6 address in brackets ([::1]:9870)
_HOST_PORT = re.compile(r"(?:\[(?P<v6>[0-9A-Fa-f:.]+)\]|(?P<host>[A-Za-z0-9._-]+)):(?P<port>[0-9]{1,5})")


def _host_port(text: str) -> tuple[str, int]:
    """``--monitor-udp HOST:PORT``: where the live monitor's datagrams go (the host must resolve)."""
    import socket

    m = _HOST_PORT.fullmatch(text)
    port = int(m["port"], 10) if m else 0
    if m is None or not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"bad HOST:PORT {text!r}: e.g. 127.0.0.1:9870 or [::1]:9870, "
                                         f"the port 1-65535")
    host = m["v6"] or m["host"]
    try:
        socket.getaddrinfo(host, port, 0, socket.SOCK_DGRAM)
    except (OSError, UnicodeError) as exc:
        raise argparse.ArgumentTypeError(f"bad HOST:PORT {text!r}: cannot resolve {host!r} "
                                         f"({getattr(exc, 'strerror', None) or exc})") from None
    return host, port


def _monitor_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--monitor-udp", type=_host_port, default=None, metavar="HOST:PORT",
                        help="real time: also stream the live monitor as UDP JSON to HOST:PORT (PlotJuggler's "
                             "UDP Server, JSON protocol; README 'Watching a trial live')")
    parser.add_argument("--no-monitor", action="store_true",
                        help="real time: no live monitor panel on the terminal (it shows when stdout is one)")


def _feel_options(parser: argparse.ArgumentParser, required: bool) -> None:
    """``fit`` and ``surface``: which feel is fitted (eq. 10 or eq. 8) and to which logged force."""
    parser.add_argument("--feel", choices=("linear", "booster"), required=required, default=None,
                        help="linear: eq. 10, F = C1 x + C2 dx/dt; booster: eq. 8 (C3 held at 1)"
                             + ("" if required else "; with LOGs and no FEEL: the feel to fit and draw"))
    parser.add_argument("--force", choices=("auto", "pedal", "pad"), default="auto",
                        help="the force fitted: pedal_force_n (the rendered feel's), pad_force_n (the rig's force "
                             "sensor); auto (default): pad for real-time rig logs with a pad force, else pedal")


def _injections(text: str):
    """--inject KIND[=VALUE]@T[,...]: the virtual rig's faults on purpose (bbw_sim.rig.faults)."""
    from .errors import UserError
    from .rig.faults import parse_injections

    try:
        return parse_injections(text)
    except UserError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _text(text: str) -> str:
    """A name or path that is not empty (an empty --rig would mean the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty")
    return text


def _path(text: str) -> Path:
    """A path that is not empty: Path('') is the current folder, which nobody means."""
    return Path(_text(text))


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="bbw-sim", description="Haptic brake-pedal driving simulator (Park 2005, EH-BBW pedal impedance).")
    p.add_argument("--version", action="version", version=f"bbw-sim {__version__}")
    p.add_argument("--config-dir", type=_path, default=None,
                   help="folder of the YAML config, e.g. LAB/config after 'bbw-sim init LAB' (default: the packaged one)")
    p.add_argument("--scenario", type=_path, default=None, help="scenario YAML (default: the packaged paper.yaml)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    t = sub.add_parser("trial", help="run one braking trial and write its log")
    t.add_argument("--model", type=_model, required=True, help="brake system, 1-5 (paper sec. 4.2)")
    t.add_argument("--situation", required=True, help="gentle-dry, gentle-wet, emergency-dry or emergency-wet")
    t.add_argument("--seed", type=_seed, default=0, help="random seed (lead brake time, the driver's trial-to-trial "
                                                        "noise); default 0")
    t.add_argument("--driver", type=_driver, default=0,
                   help="which simulated driver (its leg, reach and reaction time; config/driver.yaml); "
                        "default 0, the mean driver")
    t.add_argument("--out", type=_path, required=True, help="folder for trial.csv and trial.jsonl (never overwritten)")
    t.add_argument("--rig", type=_text, default=None,
                   help="rig config (a rig YAML, or a packaged one: lab, ci, ci-vcan): run in real time over CAN")
    t.add_argument("--with-plant", action="store_true", help="with --rig: start the virtual plant process too")
    t.add_argument("--quiet", action="store_true", help="print only the outcome line")
    t.add_argument("--display", choices=("auto", "window", "dummy", "off"), default=None,
                   help="the subject's display (with --rig: default auto, a window where there is a screen, "
                        "else SDL's off-screen dummy driver; simulated time: off)")
    t.add_argument("--plot", action="store_true", help="also draw the trial as trial.png beside its log")
    t.add_argument("--log-format", choices=("csv", "parquet"), default="csv",
                   help="simulated time: the rows as trial.csv (default) or trial.parquet (exact float64)")
    t.add_argument("--record-frames", type=_path, default=None, metavar="DIR",
                   help="save the display's frames as PNG files in DIR (20 per second of trial)")
    _monitor_options(t)

    pt = sub.add_parser("plot", help="draw a logged trial (trial.csv + trial.jsonl) as a PNG")
    pt.add_argument("folder", type=_path, help="the trial's folder")
    pt.add_argument("--png", type=_path, default=None, help="where to write the figure (default FOLDER/trial.png)")

    pl = sub.add_parser("plant", help="run the virtual pedal-motor plant (simulated leg) on the bus")
    pl.add_argument("--rig", type=_text, required=True, help="rig config naming the bus (a rig YAML, or ci / ci-vcan)")
    pl.add_argument("--model", type=_model, default=1, help="model whose nominal feel the driver has learned")
    pl.add_argument("--seed", type=_seed, default=0, help="the trial's seed (the driver's trial-to-trial noise)")
    pl.add_argument("--driver", type=_driver, default=0, help="which simulated driver is on the pedal; default 0")
    pl.add_argument("--seconds", type=_seconds, default=None, help="stop after this long (default: until SIGTERM)")
    pl.add_argument("--log-dir", type=_path, default=None, help="write plant.csv (applied torque, ...) here")
    pl.add_argument("--stats", type=_path, default=None, help="write round-trip and timing figures (JSON) here")
    pl.add_argument("--no-fifo", action="store_true", help="do not ask for SCHED_FIFO")
    pl.add_argument("--exit-with-parent", action="store_true", help="stop when the process that started it dies")
    pl.add_argument("--inject", type=_injections, default=(), metavar="KIND[=VALUE]@T[,...]",
                    help="make the rig fail on purpose at trial time T s: torque-stuck, torque-inverted, "
                         "pedal-drop[=N|=Dms], pedal-delay=N|Dms, stroke-freeze, stroke-jump=Xmm, force-offset=FN, "
                         "feedback-drop[=N|=Dms], estop (hw/README.md, 'Faults on purpose')")

    b = sub.add_parser("bench", help="run the loop against the plant and print timing figures")
    b.add_argument("--rig", type=_text, required=True, help="rig config (a rig YAML, or ci / ci-vcan)")
    b.add_argument("--with-plant", action="store_true", help="start the virtual plant process too")
    b.add_argument("--seconds", type=_seconds, default=10.0, help="how long to run (default 10)")
    b.add_argument("--model", type=_model, default=2, help="brake model (default 2: ABS with vibration)")
    b.add_argument("--situation", default="emergency-dry", help="situation of the back-to-back trials")
    b.add_argument("--no-display", action="store_true", help="run without the display process")
    b.add_argument("--no-fifo", action="store_true", help="do not ask for SCHED_FIFO")
    b.add_argument("--out", type=_path, default=None, help="keep the bench's logs here (default: a temp folder)")
    b.add_argument("--json", type=_path, default=None, help="also write the figures as JSON here")

    se = sub.add_parser("session", help="run one subject through the whole protocol (unattended, resumable)")
    se.add_argument("--subject", required=True, help="subject label: letters and digits (BIDS sub-<label>)")
    se.add_argument("--protocol", type=_text, default="park2005",
                    help="protocol file, or the packaged park2005 (the paper's sec. 4.3; default)")
    se.add_argument("--rig", type=_text, default="sim",
                    help="sim: the simulated subject in simulated time (default); a rig config (a YAML, or "
                         "lab, ci, ci-vcan): real time over CAN")
    se.add_argument("--with-plant", action="store_true",
                    help="with --rig CONFIG: against the virtual plant and its simulated subject")
    se.add_argument("--display", choices=("auto", "window", "dummy", "off"), default="auto",
                    help="real time: the subject's display (default auto)")
    se.add_argument("--out", type=_path, default=Path("logs"), help="where sessions go (default logs/)")
    se.add_argument("--seed", type=_seed, default=0, help="the session's seed (its trial order and trials)")
    se.add_argument("--driver", type=_driver, default=None,
                    help="the simulated subject's driver (default: the subject label's number, else its hash)")
    se.add_argument("--resume", action="store_true",
                    help="go on with the subject's newest session where it stopped")
    se.add_argument("--quiet", action="store_true", help="no progress display")
    se.add_argument("--plot", action="store_true", help="also draw session.png (scores and depressions by model)")
    se.add_argument("--log-format", choices=("csv", "parquet"), default="csv",
                    help="--rig sim: the trials' rows as trial.csv (default) or trial.parquet (exact float64; "
                         "each trial's log is closed while the next one runs)")
    _monitor_options(se)

    an = sub.add_parser("analyze", help="sessions into Table 1, Figures 12-14 and report.html")
    an.add_argument("sessions", type=_path, nargs="+", help="session folders, or folders holding them (e.g. logs/)")
    an.add_argument("--out", type=_path, default=Path("analysis"), help="a new folder for the results (default analysis/)")

    rp = sub.add_parser("replay", help="run a logged trial or session again: check it, show it, play its frames")
    rp.add_argument("path", type=_path, help="a trial folder, or a session folder (sub-XX/ses-YY)")
    rp.add_argument("--trial", type=_trial_number, default=None, metavar="K",
                    help="of a session: only trial K (its number in summary.csv and in its folder's name)")
    rp.add_argument("--check", action="store_true",
                    help="feed the logged inputs through the core again: every column must come out exactly "
                         "as logged (exit 1 naming the column and row if not)")
    rp.add_argument("--display", choices=("window", "dummy", "auto"), default=None,
                    help="show the trial as the subject saw it (dummy: SDL's off-screen driver)")
    rp.add_argument("--record-frames", type=_path, default=None, metavar="DIR",
                    help="write the display's frames as PNG files into DIR (a new or empty folder)")
    rp.add_argument("--speed", type=_factor, default=1.0, metavar="X",
                    help="play at X times real speed (display and --can; default 1)")
    rp.add_argument("--can", type=_text, default=None, metavar="CONFIG",
                    help="play the trial's raw frames (trial.blf) onto the bus of this rig config with their "
                         "original timing, for candump or cantools monitor; MotorCommand frames are left out")
    rp.add_argument("--with-motor-commands", action="store_true",
                    help="with --can: send the MotorCommand frames too (only on a virtual bus: never to a rig)")
    rp.add_argument("--quiet", action="store_true", help="no progress display")

    fi = sub.add_parser("fit", help="identify a pedal feel (eq. 10 linear, eq. 8 booster) from logged stroke, rate "
                                    "and force; write it as a pedal.yaml feel")
    fi.add_argument("logs", type=_path, nargs="+", metavar="LOG",
                    help="trial folders (holding trial.csv) or CSV files with pedal_stroke_m, pedal_velocity_m_s "
                         "and pedal_force_n (or pad_force_n)")
    _feel_options(fi, required=True)
    fi.add_argument("--out", type=_path, default=None, metavar="FEEL.yaml",
                    help="write the fit as a pedal.yaml feel entry here (never overwritten)")
    fi.add_argument("--name", default="measured", help="the feel's name in pedal.yaml (default: measured)")

    su = sub.add_parser("surface", help="draw the impedance surface F(x, dx/dt) of a feel, with logged points "
                                        "on it (the paper's Fig. 5)")
    su.add_argument("sources", type=_text, nargs="+", metavar="FEEL|LOG",
                    help="a FEEL.yaml written by fit, or pedal:NAME (a feel of the pedal.yaml in use, e.g. "
                         "pedal:booster); and/or LOGs, whose points are drawn (without a FEEL: fitted first, --feel)")
    _feel_options(su, required=False)
    su.add_argument("--out", type=_path, required=True, metavar="FIG.png", help="the figure (.png, .svg or .pdf; "
                                                                               "never overwritten)")

    ex = sub.add_parser("export", help="a trial or a whole session as one ASAM MDF 4 (.mf4) or Parquet file")
    ex.add_argument("path", type=_path, metavar="PATH",
                    help="a trial folder (trial.csv + trial.jsonl) or a session folder (e.g. logs/sub-01/ses-01)")
    ex.add_argument("--format", choices=("mf4", "parquet"), required=True,
                    help="mf4: ASAM MDF 4 (asammdf, MDF tools); parquet: one table (pandas, polars, R)")
    ex.add_argument("--out", type=_path, default=None, metavar="FILE",
                    help="the file to write (default PATH/trial.mf4 or PATH/session.parquet, ...; never overwritten)")
    ex.add_argument("--quiet", action="store_true", help="no progress display")

    st = sub.add_parser("study", help="a virtual replication: N simulated drivers through the protocol, then "
                                      "Table 1, Figs. 12-14 and the comparison with the paper")
    st.add_argument("--drivers", type=int, required=True, metavar="N", help="how many simulated drivers")
    st.add_argument("--seed", type=_seed, default=0, help="the study's seed (each driver's traits and session seed)")
    st.add_argument("--out", type=_path, required=True, metavar="DIR",
                    help="the study's folder (new or empty; the same command on it again resumes the study)")
    st.add_argument("--protocol", type=_text, default="park2005", help="protocol file, or park2005 (default)")
    st.add_argument("--vary", type=_path, default=None, metavar="FILE",
                    help="a YAML of config overrides (e.g. driver: {leg: {stiffness_n_per_m: {mean: 1500}}})")
    st.add_argument("--dask", type=_text, default=None, metavar="ADDRESS|local",
                    help="run the chunks on Dask: local (a LocalCluster) or a scheduler, e.g. tcp://HOST:8786")
    st.add_argument("--workers", type=int, default=None,
                    help="worker processes (default: one per core; 1: in this process); with --dask local, its workers")
    st.add_argument("--chunk-size", type=int, default=1, metavar="M", help="drivers per chunk (default 1)")
    st.add_argument("--log-format", choices=("parquet", "csv"), default="parquet",
                    help="each trial's rows as trial.parquet (default: exact, small, fast) or trial.csv (text)")
    st.add_argument("--quiet", action="store_true", help="no progress display")

    i = sub.add_parser("init", help="copy the default configs, scenarios and DBC into a lab folder to edit")
    i.add_argument("folder", type=_path, help="a new (or empty) folder")
    return p


def _refuse_existing(path: Path | None, option: str) -> None:
    """Writers never overwrite: refuse ``path`` up front (before any work) when it exists."""
    if path is not None and (path.exists() or path.is_symlink()):
        raise UserError(f"{path} already exists and is never overwritten: choose another {option}")


def cmd_trial(args: argparse.Namespace) -> int:
    from .trial import TrialSpec
    from .config import load_config

    if args.monitor_udp is not None and args.rig is None:
        raise UserError("--monitor-udp needs --rig CONFIG: the monitor watches the real-time loop")
    if args.plot:
        _refuse_existing(args.out / TRIAL_PNG, "--out (--plot draws OUT/trial.png)")
    cfg = load_config(args.config_dir, args.scenario, args.rig)
    spec = TrialSpec(args.model, args.situation, args.seed, args.driver)
    spec.validate(cfg)
    from .timebase.single import run_single

    if args.rig is not None and args.log_format != "csv":
        raise UserError("--log-format parquet is for simulated time: a real-time trial logs its rows as they come, "
                        "in trial.csv")
    rc = run_single(cfg, spec, args.out, realtime=args.rig is not None, with_plant=args.with_plant,
                    quiet=args.quiet, display=args.display, record_frames=args.record_frames,
                    monitor=not args.no_monitor, monitor_udp=args.monitor_udp, row_format=args.log_format)
    if args.plot:
        cmd_plot(argparse.Namespace(folder=args.out, png=None))
    return rc


def cmd_plot(args: argparse.Namespace) -> int:
    from . import console
    from .analysis.plots import plot_trial

    png = args.png or args.folder / TRIAL_PNG
    if png.exists() or png.is_symlink():
        raise UserError(f"{png} already exists; choose another --png")
    console.info(f"  plot: {plot_trial(args.folder, png)}")
    return 0


def cmd_plant(args: argparse.Namespace) -> int:
    from .rig.plant import run_plant
    from .trial import TrialSpec
    from .config import load_config

    _refuse_existing(args.stats, "--stats")
    cfg = load_config(args.config_dir, args.scenario, args.rig)
    spec = TrialSpec(args.model, next(iter(cfg.scenario.situations)), args.seed, args.driver)
    spec.validate(cfg)
    return run_plant(cfg, spec, cfg.files["rig"], seconds=args.seconds, log_dir=args.log_dir, stats_path=args.stats,
                     fifo=not args.no_fifo, exit_with_parent=args.exit_with_parent, injections=args.inject)


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench.realtime import run_bench
    from .config import load_config

    _refuse_existing(args.json, "--json")
    cfg = load_config(args.config_dir, args.scenario, args.rig)
    return run_bench(cfg, model=args.model, situation=args.situation, seconds=args.seconds,
                     with_plant=args.with_plant, display_on=not args.no_display, fifo=not args.no_fifo,
                     out=args.out, json_path=args.json)


def cmd_init(args: argparse.Namespace) -> int:
    from . import console
    from .config import init_lab_folder

    written = init_lab_folder(args.folder)
    d = args.folder
    console.info(f"wrote {len(written)} files into {d}: edit them, then run for example")
    console.info(f"  bbw-sim --config-dir {d / 'config'} --scenario {d / 'scenarios' / 'paper.yaml'} "
                 f"trial --model 4 --situation emergency-wet --out runs/t1 --rig {d / 'config' / 'rig.yaml'}")
    return 0


def cmd_session(args: argparse.Namespace) -> int:
    from .session.runner import run_session
    from .config import load_config

    if args.with_plant and args.rig == "sim":
        raise UserError("--with-plant needs --rig CONFIG (a real-time session on a bus)")
    if args.monitor_udp is not None and args.rig == "sim":
        raise UserError("--monitor-udp needs --rig CONFIG: the monitor watches the real-time loop")
    if args.log_format != "csv" and args.rig != "sim":
        raise UserError("--log-format parquet is for --rig sim: a real-time trial logs its rows as they come, as CSV")
    cfg = load_config(args.config_dir, args.scenario, None if args.rig == "sim" else args.rig)
    return run_session(cfg, subject=args.subject, protocol=args.protocol, out=args.out, seed=args.seed,
                       resume=args.resume, rig=args.rig, with_plant=args.with_plant, display=args.display,
                       driver=args.driver, quiet=args.quiet, plot=args.plot, monitor=not args.no_monitor,
                       monitor_udp=args.monitor_udp, row_format=args.log_format)


def cmd_analyze(args: argparse.Namespace) -> int:
    from . import console
    from .analysis.sessions import analyze

    out, a = analyze(args.sessions, args.out)
    for p in a.problems:
        console.warn(f"not read: {p}")
    console.info(f"{len(a.sessions)} session(s), {len(a.trials)} experiment trials -> {out}: table1.csv, "
                 f"table1.md, fig12-14 PNGs, report.html")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from .replay.check import replay
    from .config import load_config

    if args.with_motor_commands and args.can is None:
        raise UserError("--with-motor-commands goes with --can CONFIG")
    show = args.display is not None or args.record_frames is not None
    return replay(args.path, args.trial, check=args.check, display=args.display, record_frames=args.record_frames,
                  speed=args.speed, can_cfg=load_config(args.config_dir, None, args.can) if args.can else None,
                  with_motor_commands=args.with_motor_commands, quiet=args.quiet,
                  look_cfg=load_config(args.config_dir) if show else None)


def _pedal_feels(config_dir: Path | None) -> tuple[object, Path, object]:
    """``fit`` and ``surface``: the pedal.yaml in use (validated), its path, and ``check(where, data=None)``,
    which validates ``data`` (None: the YAML file ``where``) as that pedal.yaml's ``feels:`` mapping
    through its schema and returns the feels, or raises a ConfigError naming ``where`` (analysis/
    imports no config: the schema is handed to it)."""
    from .config import PedalConfig, config_dir_or_default, read_yaml, validate

    path = config_dir_or_default(config_dir) / "pedal.yaml"
    raw = read_yaml(path)
    pedal = validate(PedalConfig, raw, path)

    def check(where: Path, data: object = None) -> object:
        feels = read_yaml(where) if data is None else data
        if isinstance(feels, dict) and "feels" in feels:
            raise UserError(f"{where} is a whole pedal.yaml, not a FEEL file: draw one of its feels with "
                            f"--config-dir {where.parent} and pedal:NAME")
        return validate(PedalConfig, {**raw, "feels": feels}, where).feels

    return pedal, path, check


def cmd_fit(args: argparse.Namespace) -> int:
    from . import console
    from .analysis.fit import fit_logs

    _refuse_existing(args.out, "--out")
    pedal, _, check = _pedal_feels(args.config_dir)
    r = fit_logs(args.logs, args.feel, force=args.force, out=args.out, name=args.name,
                 max_stroke_m=pedal.max_stroke_m, check_feels=check)
    for note in r.notes:
        console.warn(note)
    console.param_table(r.feel.title, r.feel.table_rows(), r.lines())
    if r.refused is not None:
        raise UserError(r.refused)
    return 0


def cmd_surface(args: argparse.Namespace) -> int:
    from . import console
    from .analysis.surface import draw_surface

    _refuse_existing(args.out, "--out")
    pedal, path, check = _pedal_feels(args.config_dir)
    r = draw_surface(args.sources, args.out, feel=args.feel, force=args.force, pedal=pedal, pedal_path=path,
                     check_feels=check)
    for note in r.notes:
        console.warn(note)
    if r.fit is not None:
        console.param_table(r.fit.title, r.fit.table_rows(), r.fit.summary_lines())
    console.info(r.summary())
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from . import console
    from .analysis.export import export
    from .trial import UNITS

    done = export(args.path, args.format, args.out, units=UNITS,
                  progress=lambda total: console.SessionProgress(total, 0, args.quiet))
    for note in done.notes:
        console.warn(note)
    console.info(f"{done.kind} {args.path} -> {done.out}: {done.trials} trial(s), {done.rows} rows, "
                 f"{done.columns} columns")
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    from .study.runner import run_study, start_workers
    from .config import load_config

    start_workers(args.workers, args.dask)  # they warm up while the config and the protocol are read

    cfg = load_config(args.config_dir, args.scenario, None)
    return run_study(cfg, drivers=args.drivers, seed=args.seed, out=args.out, protocol=args.protocol, vary=args.vary,
                     dask=args.dask, workers=args.workers, chunk_size=args.chunk_size, quiet=args.quiet,
                     row_format=args.log_format)


HANDLERS = {"export": cmd_export, "fit": cmd_fit, "surface": cmd_surface, "trial": cmd_trial, "plot": cmd_plot, "plant": cmd_plant, "bench": cmd_bench, "init": cmd_init,
            "session": cmd_session, "analyze": cmd_analyze, "replay": cmd_replay, "study": cmd_study}


def main(argv: Sequence[str] | None = None) -> int:
    from .console import error_line, notice

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return HANDLERS[args.command](args)
    except UserError as exc:
        error_line(str(exc))
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        notice("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
