"""``python -m bbw_sim.display``: render one screen to a PNG, or run a short synthetic demo.

    python -m bbw_sim.display screenshot docs/img/display-braking.png --gap-m 20 --speed-kmh 72 --phase BRAKING
    python -m bbw_sim.display demo --seconds 8 [--driver window|dummy] [--record runs/frames]

The demo drives the real :class:`~.runner.DisplayProcess` with a lead car
closing from 55 m to 8 m while the speed falls to zero, then shows the rating
prompt, and prints the events that come back (keys 1-5, P, Esc).
"""

from __future__ import annotations

import argparse
import sys
import time

from ..config.display import default_lead_width_m, load_display_config
from ..errors import EXIT_USER_ERROR, UserError
from .snapshot import Phase, SharedSnapshot, Snapshot, visual_angle_rad

KMH_PER_M_S = 3.6


def _screenshot(args: argparse.Namespace) -> None:
    from .renderer import render_snapshot_png

    snap = Snapshot(
        t_s=0.0,
        gap_m=args.gap_m,
        lead_visual_angle_rad=visual_angle_rad(args.lead_width_m, args.gap_m),
        speed_m_s=args.speed_kmh / KMH_PER_M_S,
        phase=Phase[args.phase],
        estop=args.estop,
        message=args.message,
        trial=args.trial,
    )
    out = render_snapshot_png(snap, args.out, load_display_config(args.config), args.lead_width_m)
    print(out)


def _demo(args: argparse.Namespace) -> None:
    from .runner import DisplayProcess

    shared = SharedSnapshot()
    display = DisplayProcess(
        shared,
        load_display_config(args.config),
        lead_width_m=args.lead_width_m,
        driver=args.driver,
        record_frames_dir=args.record,
    )
    display.start()
    if not display.wait_ready(15):
        raise UserError("display: the display process did not start (see the messages above)")
    print(f"display: {display.driver_used} driver", file=sys.stderr)
    t0 = time.monotonic()
    approach = 0.75 * args.seconds
    try:
        while (t := time.monotonic() - t0) < args.seconds and display.is_alive():
            f = min(t / approach, 1.0)
            gap = 55.0 - 47.0 * f
            phase = Phase.BRAKING if f < 1.0 else Phase.RATING
            shared.write(
                Snapshot(
                    t,
                    gap,
                    visual_angle_rad(args.lead_width_m, gap),
                    27.78 * (1.0 - f),
                    phase,
                    False,
                    display.estop.is_set(),
                    0,
                    1,
                )
            )
            for ev in display.events.poll():
                print(ev)
            time.sleep(0.05)
    finally:
        display.stop()
    print(f"display: {display.frames_drawn} frames, {display.late_frames} late", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bbw_sim.display", description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=None, help="display YAML (default: the packaged display.yaml)")
    parser.add_argument("--lead-width-m", type=float, default=None, help="m (default: the vehicle config's lead car)")
    sub = parser.add_subparsers(dest="command", required=True)
    shot = sub.add_parser("screenshot", help="render one snapshot to a PNG")
    shot.add_argument("out")
    shot.add_argument("--gap-m", type=float, default=20.0)
    shot.add_argument("--speed-kmh", type=float, default=72.0)
    shot.add_argument("--phase", choices=[p.name for p in Phase], default="BRAKING")
    shot.add_argument("--trial", type=int, default=0)
    shot.add_argument("--message", type=int, default=0)
    shot.add_argument("--estop", action="store_true")
    demo = sub.add_parser("demo", help="run the display process on a synthetic approach")
    demo.add_argument("--seconds", type=float, default=8.0)
    demo.add_argument("--driver", choices=["auto", "window", "dummy"], default=None)
    demo.add_argument("--record", default=None, help="save numbered PNG frames into this directory")
    args = parser.parse_args(argv)
    if args.lead_width_m is None:
        args.lead_width_m = default_lead_width_m()
    try:
        _screenshot(args) if args.command == "screenshot" else _demo(args)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    return 0


if __name__ == "__main__":
    sys.exit(main())
