"""``bbw-sim bench``: the real-time loop against the plant, with display and logging on, and its figures.

Prints tick lateness p50/p99/p99.9/max, overruns per 10^4 ticks, the round
trip (PedalState sent by the plant -> the MotorCommand answering it, received
by the plant) p50/p99/max, tick compute p50/p99, CPU use of each process and
frames rejected -- against the loop's targets (:data:`TARGETS`).  Never a mean.  Then the
in-process costs of :mod:`.microbench` (codec, display hand-over, one physics
tick), medians without targets; ``--json`` has them under ``in_process_us``.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from .. import console
from ..errors import UserError
from ..io.files import write_new
from ..trial import SimConfig, TrialSpec
from . import micro as microbench

TARGETS = {  # what the 1 kHz loop must meet on the rig
    "lateness_p99_us": 50.0,
    "lateness_p99_9_us": 250.0,
    "overruns_per_10k": 1.0,
    "round_trip_p99_us": 1000.0,
    "compute_p99_us": 150.0,
}
PLANT_STATS_WAIT_S = 10.0  # s, for the plant to write its figures after SIGTERM


def _back_to_back(model: int, situation: str) -> Any:
    seed = 0
    while True:
        yield TrialSpec(model, situation, seed)
        seed += 1


def run_bench(
    cfg: SimConfig,
    *,
    model: int,
    situation: str,
    seconds: float,
    with_plant: bool,
    display_on: bool,
    fifo: bool,
    out: Path | None,
    json_path: Path | None,
) -> int:
    """Back-to-back trials through :meth:`LiveLoop.run` for ``seconds``; print the figures."""
    from ..timebase.live import LiveLoop
    from ..timebase.live.loop import realtime_warnings

    TrialSpec(model, situation, 0).validate(cfg)
    if not with_plant:
        raise UserError("bench needs the virtual plant (--with-plant): it measures the round trip at the rig end")
    if not (math.isfinite(seconds) and seconds > 0):
        raise UserError(f"--seconds must be a positive number, got {seconds}")
    keep = out is not None
    out = Path(out) if keep else Path(tempfile.mkdtemp(prefix="bbw-bench-"))
    plant_stats = out / "plant-stats.json" if keep else Path(tempfile.mkdtemp(prefix="bbw-bench-plant-")) / "p.json"
    console.realtime_warnings(realtime_warnings(cfg, fifo))  # before the loop, not only in --json's setup
    display = None
    if display_on:
        from ..config.display import display_parts
        from ..display.loopside import LoopDisplay

        display = LoopDisplay.start(*display_parts(cfg))
    console.info(
        f"bench: {seconds:.0f} s of back-to-back trials (model {model}, {situation}) on "
        f"{cfg.rig.bus.interface}:{cfg.rig.bus.channel}, display {'on' if display else 'off'}, logging on"
    )
    try:
        driver = LiveLoop(cfg, with_plant=True, display=display, fifo=fifo, plant_stats=plant_stats)
        rep = driver.run(
            _back_to_back(model, situation), lambda i, s: out / "run" / f"trial-{i + 1:04d}", seconds=seconds
        )
        display_cpu = math.nan
        if display is not None:
            display_cpu = display.cpu_fraction()
    finally:
        if display is not None:
            display.stop()
    deadline = time.monotonic() + PLANT_STATS_WAIT_S
    while not plant_stats.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    try:
        ps = json.loads(plant_stats.read_text())
    except (OSError, json.JSONDecodeError):
        ps = {}
    s = rep.stats.summary()
    rt = ps.get("round_trip_s", {})
    fig = {
        "seconds": rep.wall_s,
        "ticks_run": s["ticks_run"],
        "lateness_p50_us": s["lateness_p50_us"],
        "lateness_p99_us": s["lateness_p99_us"],
        "lateness_p99_9_us": s["lateness_p99_9_us"],
        "lateness_max_us": s["lateness_max_us"],
        "overruns_per_10k": s["overruns_per_10k"],
        "ticks_missed": s["ticks_missed"],
        "worst_resync_us": s["resync_lateness_max_us"],
        "round_trip_p50_us": rt.get("p50", math.nan) * 1e6,
        "round_trip_p99_us": rt.get("p99", math.nan) * 1e6,
        "round_trip_max_us": rt.get("max", math.nan) * 1e6,
        "round_trip_samples": ps.get("round_trip_samples", 0),
        "compute_p50_us": s["compute_p50_us"],
        "compute_p99_us": s["compute_p99_us"],
        "cpu_simulator": rep.cpu_fraction,
        "cpu_plant": ps.get("cpu_fraction", math.nan),
        "cpu_display": display_cpu,
        "cpu_log_writer": rep.writer_cpu_fraction,
        "frames_rejected_simulator": rep.link.rx.counts.rejected,
        "frames_rejected_plant": ps.get("frames", {}).get("rejected", math.nan),
        "watchdog_faults_simulator": sum(1 for _ in rep.link.fault_log if _ == "pedal_state_watchdog"),
        "watchdog_faults_plant": ps.get("watchdog_faults", math.nan),
        "plant_lateness_p99_us": ps.get("timing", {}).get("lateness_p99_us", math.nan),
        "plant_overruns_per_10k": ps.get("timing", {}).get("overruns_per_10k", math.nan),
        "trials": sum(1 for t in rep.trials if t.outcome in ("stopped", "collision", "timeout")),
        "setup": list(rep.result.setup) + list(rep.result.warnings) + list(ps.get("setup", [])),
        "bus": f"{cfg.rig.bus.interface}:{cfg.rig.bus.channel}",
        "display": display is not None,
    }
    rows: list[tuple[str, str, str, str]] = []

    def row(name: str, key: str, unit: str = "us", fmt: str = "{:.0f}") -> None:
        v = fig[key]
        tgt = TARGETS.get(key)
        verdict = "" if tgt is None or not math.isfinite(v) else ("ok" if v <= tgt else f"MISSED x{v / tgt:.1f}")
        rows.append(
            (
                name,
                (fmt.format(v) + f" {unit}") if math.isfinite(v) else "n/a",
                f"<= {tgt:g} {unit}" if tgt is not None else "",
                verdict,
            )
        )

    row("tick lateness p50", "lateness_p50_us", fmt="{:.1f}")
    row("tick lateness p99", "lateness_p99_us", fmt="{:.1f}")
    row("tick lateness p99.9", "lateness_p99_9_us")
    row("tick lateness max", "lateness_max_us")
    row("overruns per 10^4 ticks", "overruns_per_10k", unit="", fmt="{:.1f}")
    row("worst stall (resync)", "worst_resync_us")
    row("round trip p50", "round_trip_p50_us")
    row("round trip p99", "round_trip_p99_us")
    row("round trip max", "round_trip_max_us")
    row("tick compute p50", "compute_p50_us", fmt="{:.1f}")
    row("tick compute p99", "compute_p99_us", fmt="{:.1f}")
    for who in ("simulator", "plant", "display", "log_writer"):
        v = fig[f"cpu_{who}"]
        rows.append((f"CPU {who.replace('_', ' ')}", f"{v * 100:.0f} %" if math.isfinite(v) else "n/a", "", ""))
    rows.append(
        (
            "frames rejected (sim / plant)",
            f"{fig['frames_rejected_simulator']} / {fig['frames_rejected_plant']}",
            "",
            "",
        )
    )
    rows.append(
        (
            "watchdog faults (sim / plant)",
            f"{fig['watchdog_faults_simulator']} / {fig['watchdog_faults_plant']}",
            "",
            "",
        )
    )
    console.figures_table("bbw-sim bench", rows)
    console.info(
        f"{fig['ticks_run']} ticks, {fig['trials']} trials, {fig['round_trip_samples']} round trips; bus {fig['bus']}"
    )
    for line in fig["setup"]:
        console.info(f"  {line}")
    costs = microbench.measure()  # after the live run: it must not compete with the loop for the CPU
    microbench.print_table(costs)
    fig["in_process_us"] = {label: value for label, value, _unit in costs}
    if not keep:
        shutil.rmtree(out, ignore_errors=True)
        shutil.rmtree(plant_stats.parent, ignore_errors=True)
    if json_path:
        write_new(Path(json_path), json.dumps(fig, indent=1, default=float), "--json")
    return 0
