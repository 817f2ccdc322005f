"""Command line: ``bbw-sim trial | plant | bench``.

Every error a user can cause ends in one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import NoReturn, Sequence

from .errors import EXIT_USER_ERROR, UserError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2 (argparse prints usage too)
        self.exit(EXIT_USER_ERROR, f"{self.prog}: error: {message}\n")


def _seed(text: str) -> int:
    try:
        v = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad seed '{text}': a seed is an integer from 0 to 2^63-1") from None
    if not 0 <= v < 2**63:
        raise argparse.ArgumentTypeError(f"bad seed {v}: a seed is an integer from 0 to 2^63-1")
    return v


def _model(text: str) -> int:
    try:
        return int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"unknown model '{text}': models are numbered 1 to 5") from None


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="bbw-sim", description="Haptic brake-pedal driving simulator (Park 2005, EH-BBW pedal impedance).")
    p.add_argument("--config-dir", type=Path, default=None, help="folder of the YAML config (default: config/)")
    p.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: scenarios/paper.yaml)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    t = sub.add_parser("trial", help="run one braking trial and write its log")
    t.add_argument("--model", type=_model, required=True, help="brake system, 1-5 (paper sec. 4.2)")
    t.add_argument("--situation", required=True, help="gentle-dry, gentle-wet, emergency-dry or emergency-wet")
    t.add_argument("--seed", type=_seed, default=0, help="random seed (lead brake time, reaction time); default 0")
    t.add_argument("--out", type=Path, required=True, help="folder for trial.csv and trial.jsonl (never overwritten)")
    t.add_argument("--rig", type=Path, default=None,
                   help="rig config (config/rig.yaml or config/rig-ci.yaml): run in real time over CAN")
    t.add_argument("--with-plant", action="store_true", help="with --rig: start the virtual plant process too")
    t.add_argument("--quiet", action="store_true", help="print only the outcome line")
    t.add_argument("--display", choices=("auto", "window", "dummy", "off"), default=None,
                   help="the subject's display (with --rig: default auto, a window where there is a screen, "
                        "else SDL's off-screen dummy driver; simulated time: off)")
    t.add_argument("--plot", action="store_true", help="also draw the trial as trial.png beside its log")
    t.add_argument("--record-frames", type=Path, default=None, metavar="DIR",
                   help="save the display's frames as PNG files in DIR (20 per second of trial)")

    pt = sub.add_parser("plot", help="draw a logged trial (trial.csv + trial.jsonl) as a PNG")
    pt.add_argument("folder", type=Path, help="the trial's folder")
    pt.add_argument("--png", type=Path, default=None, help="where to write the figure (default FOLDER/trial.png)")

    pl = sub.add_parser("plant", help="run the virtual pedal-motor plant (simulated leg) on the bus")
    pl.add_argument("--rig", type=Path, required=True, help="rig config naming the bus (config/rig-ci.yaml)")
    pl.add_argument("--model", type=_model, default=1, help="model whose nominal feel the driver has learned")
    pl.add_argument("--seed", type=_seed, default=0, help="the trial's seed (the driver's reaction time)")
    pl.add_argument("--seconds", type=float, default=None, help="stop after this long (default: until SIGTERM)")
    pl.add_argument("--log-dir", type=Path, default=None, help="write plant.csv (applied torque, ...) here")
    pl.add_argument("--stats", type=Path, default=None, help="write round-trip and timing figures (JSON) here")
    pl.add_argument("--no-fifo", action="store_true", help="do not ask for SCHED_FIFO")
    pl.add_argument("--exit-with-parent", action="store_true", help="stop when the process that started it dies")

    b = sub.add_parser("bench", help="run the loop against the plant and print timing figures")
    b.add_argument("--rig", type=Path, required=True, help="rig config (config/rig-ci.yaml)")
    b.add_argument("--with-plant", action="store_true", help="start the virtual plant process too")
    b.add_argument("--seconds", type=float, default=10.0, help="how long to run (default 10)")
    b.add_argument("--model", type=_model, default=2, help="brake model (default 2: ABS with vibration)")
    b.add_argument("--situation", default="emergency-dry", help="situation of the back-to-back trials")
    b.add_argument("--no-display", action="store_true", help="run without the display process")
    b.add_argument("--no-fifo", action="store_true", help="do not ask for SCHED_FIFO")
    b.add_argument("--out", type=Path, default=None, help="keep the bench's logs here (default: a temp folder)")
    b.add_argument("--json", type=Path, default=None, help="also write the figures as JSON here")
    return p


def cmd_trial(args: argparse.Namespace) -> int:
    from .io.triallog import TrialLogWriter
    from .study import TrialSpec, load_study, run_trial

    cfg = load_study(args.config_dir, args.scenario, args.rig)
    spec = TrialSpec(args.model, args.situation, args.seed)
    spec.validate(cfg)
    if args.rig is not None:
        from .rig.loop import run_trial_realtime  # the real-time shell

        rc = run_trial_realtime(cfg, spec, args.out, with_plant=args.with_plant, quiet=args.quiet,
                                rig_path=args.rig, display=args.display or "auto",
                                record_frames=args.record_frames)
        _maybe_plot(args)
        return rc
    on_display = None
    if args.record_frames is not None:
        from .display.loopside import snapshot_of
        from .display.record import FrameRecorder

        recorder = FrameRecorder(args.record_frames, cfg.vehicle.lead_car.width_m)
        on_display = lambda sim, t: recorder.add(snapshot_of(sim, t, False))  # noqa: E731
    t0 = time.perf_counter()
    with TrialLogWriter(args.out) as log:
        from .study import SimCore

        meta = SimCore(cfg, spec).metadata()
        log.event("trial", t_s=0.0, mode="simulated-time", **meta)
        result = run_trial(cfg, spec, on_row=log.row,
                           on_event=lambda e: log.event(e.name, t_s=e.t_s, **e.fields), on_display=on_display)
        log.event("end", t_s=result.duration_s, **result.summary)
    wall = time.perf_counter() - t0
    print_outcome(result.summary, result.metadata, args.out, wall, result.duration_s, args.quiet)
    _maybe_plot(args)
    return 0


def _maybe_plot(args: argparse.Namespace) -> None:
    if getattr(args, "plot", False):
        from .analysis.plots import plot_trial

        png = plot_trial(args.out, args.out / "trial.png")
        print(f"  plot: {png}")


def print_outcome(s: dict, meta: dict, out: Path, wall_s: float, sim_s: float, quiet: bool,
                  extra: str | None = None) -> None:
    if s["outcome"] == "collision":
        what = (f"COLLISION at {s['collision_speed_m_s'] * 3.6:.1f} km/h "
                f"(closing {s['collision_relative_speed_m_s'] * 3.6:.1f} km/h)")
    elif s["outcome"] == "stopped":
        what = f"stopped {s['stop_gap_m']:.2f} m behind the lead car"
    else:
        what = "timed out (never stopped)"
    line = (f"model {meta['model']} {meta['situation']} seed {meta['seed']}: {what}; "
            f"ABS cycles {s['abs_cycles']}; peak stroke {s['peak_stroke_m'] * 1000:.1f} mm")
    if quiet:
        print(line)
        return
    from rich.console import Console

    con = Console(highlight=False, soft_wrap=True)
    con.print(f"[bold]{line}[/bold]")
    con.print(f"  {sim_s:.2f} s of trial in {wall_s:.2f} s wall ({sim_s / wall_s if wall_s > 0 else math.inf:.1f}x real time); "
              f"log: {out / 'trial.csv'}, {out / 'trial.jsonl'}")
    if extra:
        con.print(f"  {extra}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handlers = {"trial": cmd_trial, "plot": cmd_plot, "plant": cmd_plant, "bench": cmd_bench}
    try:
        return handlers[args.command](args)
    except UserError as exc:
        print(f"bbw-sim: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("bbw-sim: interrupted", file=sys.stderr)
        return 130


def cmd_plot(args: argparse.Namespace) -> int:
    from .analysis.plots import plot_trial

    png = args.png or args.folder / "trial.png"
    if png.exists():
        raise UserError(f"{png} already exists; choose another --png")
    print(plot_trial(args.folder, png))
    return 0


def cmd_plant(args: argparse.Namespace) -> int:
    from .rig.plant import run_plant
    from .study import TrialSpec, load_study

    cfg = load_study(args.config_dir, args.scenario, args.rig)
    spec = TrialSpec(args.model, next(iter(cfg.scenario.situations)), args.seed)
    spec.validate(cfg)
    return run_plant(cfg, spec, args.rig, seconds=args.seconds, log_dir=args.log_dir, stats_path=args.stats,
                     fifo=not args.no_fifo, exit_with_parent=args.exit_with_parent)


def cmd_bench(args: argparse.Namespace) -> int:
    from .rig.bench import run_bench

    return run_bench(args)


if __name__ == "__main__":
    sys.exit(main())
