"""Rig errors a user can cause: one clear line, exit status 2, nothing half-written."""

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CONFIG_DIR, DBC_PATH

REPO = Path(__file__).resolve().parents[2]


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "bbw_sim.cli", *args], capture_output=True, text=True, cwd=REPO, timeout=60
    )


def one_line(p):
    lines = [ln for ln in p.stderr.strip().splitlines() if ln]
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    return lines[0]


def rig_variant(tmp_path, old, new, base="rig.yaml"):
    text = (CONFIG_DIR / base).read_text().replace("dbc: ../hw/pedal_rig.dbc", f"dbc: {DBC_PATH}", 1)
    assert old in text
    path = tmp_path / f"rig-{abs(hash(new))}.yaml"
    path.write_text(text.replace(old, new, 1))
    return path


TRIAL = ("trial", "--model", "1", "--situation", "gentle-dry", "--display", "off")


def test_bus_that_cannot_be_opened(tmp_path):
    # this machine's kernel has no SocketCAN (and where it has, there is no such channel)
    rig = rig_variant(tmp_path, "channel: can0", "channel: bbwnocan7")
    line = one_line(run(*TRIAL, "--rig", str(rig), "--out", str(tmp_path / "o")))
    assert "cannot open CAN bus" in line and "bbwnocan7" in line
    assert not (tmp_path / "o" / "trial.csv").exists()


def test_unknown_interface(tmp_path):
    rig = rig_variant(tmp_path, "interface: socketcan", "interface: warpdrive")
    line = one_line(run(*TRIAL, "--rig", str(rig), "--out", str(tmp_path / "o")))
    assert "warpdrive" in line and "Unknown interface" in line


def test_missing_dbc(tmp_path):
    rig = rig_variant(tmp_path, f"dbc: {DBC_PATH}", "dbc: hw/gone.dbc")
    line = one_line(run(*TRIAL, "--rig", str(rig), "--out", str(tmp_path / "o")))
    assert "DBC not found" in line and "gone.dbc" in line


def test_missing_rig_config(tmp_path):
    line = one_line(run(*TRIAL, "--rig", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "o")))
    assert "nope.yaml" in line and "not found" in line


def test_multicast_outside_the_namespace_is_refused(tmp_path):
    line = one_line(run(*TRIAL, "--rig", str(CONFIG_DIR / "rig-ci.yaml"), "--out", str(tmp_path / "o")))
    assert "udp_multicast" in line and "tools/ci-bus" in line


@pytest.mark.parametrize(
    "key, bad, allowed",
    [
        ("lock_memory: true", "lock_memory: true\ncontroller: {max_torque_nm: -5}", "greater than 0"),
        ("lock_memory: true", "lock_memory: true\ncontroller: {watchdog_s: fast}", "number"),
    ],
)
def test_bad_rig_values(tmp_path, key, bad, allowed):
    rig = rig_variant(tmp_path, key, bad)
    line = one_line(run(*TRIAL, "--rig", str(rig), "--out", str(tmp_path / "o")))
    assert allowed in line and rig.name in line


def test_a_rig_file_needs_no_copy_of_the_controller_or_the_rates(tmp_path):
    """The rates live in timing.yaml and the controller in controller.yaml: a rig YAML states
    only its bus, its DBC and where it differs; stating a rate there is an unknown key."""
    rig = rig_variant(tmp_path, "lock_memory: true", "lock_memory: true\ncontrol_rate_hz: 1000.0")
    line = one_line(run(*TRIAL, "--rig", str(rig), "--out", str(tmp_path / "o")))
    assert "control_rate_hz" in line and "unknown key" in line
