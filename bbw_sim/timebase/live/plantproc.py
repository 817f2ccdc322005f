"""Starting and stopping the virtual plant process (``bbw-sim plant``) beside the live loop."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

from ...trial import SimConfig, TrialSpec

PLANT_STOP_TIMEOUT_S = 5.0  # s, for the plant to stop after SIGTERM before it is killed


def start_plant(
    cfg: SimConfig, spec: TrialSpec, stats_path: Path | None = None, log_dir: Path | None = None
) -> subprocess.Popen:
    """Start ``bbw-sim plant`` as its own process on the same bus, with the same config files."""
    cmd = [
        sys.executable,
        "-m",
        "bbw_sim",
        "--config-dir",
        str(cfg.files["vehicle"].parent),
        "--scenario",
        str(cfg.files["scenario"]),
        "plant",
        "--rig",
        str(cfg.files["rig"]),
        "--model",
        str(spec.model),
        "--seed",
        str(spec.seed),
        "--driver",
        str(spec.driver),
        "--exit-with-parent",
    ]
    if stats_path is not None:
        cmd += ["--stats", str(stats_path)]
    if log_dir is not None:
        cmd += ["--log-dir", str(log_dir)]
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL)


def stop_plant(proc: subprocess.Popen | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(PLANT_STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
