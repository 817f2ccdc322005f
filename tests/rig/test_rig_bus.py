"""The bus from config (bbw_sim/rig/bus.py) and a two-process round trip over tools/ci-bus.

The round trip (hw/README.md, "Testing without a rig") runs a rig echo and a
simulator as two child processes on the test bus: the simulator sends
MotorCommands at 1 kHz, the echo answers each with a PedalState whose stroke
encodes the torque, then the simulator sends the disable frame.  Under
``CI=true`` the test fails if the bus cannot be set up; elsewhere it skips.
The bus used is printed (``pytest -s``) and named in every assertion message.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import textwrap
import time

import pytest
from conftest import CONFIG_DIR, DBC_PATH, REPO_ROOT, _skip_or_fail

from bbw_sim.config import BusConfig, load_config
from bbw_sim.errors import RigError
from bbw_sim.rig import bus as B
from bbw_sim.rig.protocol import NODE_RIG, RigProtocol

CI_BUS = REPO_ROOT / "tools" / "ci-bus"
ROUND_TRIP_FRAMES = 300  # MotorCommands sent by the simulator child, at 1 kHz
STROKE_PER_TORQUE_M_PER_NM = 1e-3  # what the echo rig reports: stroke = torque * this
READY_TIMEOUT_S = 15.0
#: s, per MotorCommand, a hang guard only: the exchanges are in lock step (the next command leaves once
#: the reply to this one is in), so a late reply is never missing, and only an echo that is gone (or a
#: reply lost on the bus) waits this long; the first such ends the exchanges
REPLY_HANG_GUARD_S = 10.0
#: s, for the whole two-process exchange: the exchanges, and one hang guard for a reply that never comes
CHILD_TIMEOUT_S = 60.0 + REPLY_HANG_GUARD_S
UDP_PORT_BASE = 43200  # a private udp_multicast port per test run, so other users of bbw-ci do not interfere
UDP_PORT_SPAN = 10000


# --------------------------------------------------------------------------- config -> bus
def test_the_dbc_path_is_relative_to_the_rig_file(tmp_path):
    cfg = load_config(rig="lab")
    assert cfg.files["dbc"] == DBC_PATH.resolve()
    assert B.load_protocol(cfg).version >= 1
    (tmp_path / "rigs").mkdir()
    (tmp_path / "rigs" / "r.yaml").write_text((CONFIG_DIR / "rig.yaml").read_text())
    with pytest.raises(RigError, match=r"DBC not found: .*/hw/pedal_rig.dbc"):
        B.load_protocol(load_config(rig=tmp_path / "rigs" / "r.yaml"))
    absolute = (CONFIG_DIR / "rig.yaml").read_text().replace("../hw/pedal_rig.dbc", str(DBC_PATH))
    (tmp_path / "rigs" / "a.yaml").write_text(absolute)
    assert load_config(rig=tmp_path / "rigs" / "a.yaml").files["dbc"] == DBC_PATH


def test_configured_torque_limit_must_fit_the_frame(tmp_path):
    """A DBC whose MotorCommand cannot carry the configured limit (the schema bounds it at 200 N*m,
    the packaged DBC's range; a rig's own DBC may be narrower)."""
    dbc = tmp_path / "narrow.dbc"
    dbc.write_text(
        DBC_PATH.read_text().replace(
            "SG_ torque_nm : 0|16@1- (0.01,0) [-200|200]", "SG_ torque_nm : 0|16@1- (0.01,0) [-100|100]"
        )
    )
    rig = tmp_path / "narrow.yaml"
    rig.write_text((CONFIG_DIR / "rig.yaml").read_text().replace("../hw/pedal_rig.dbc", str(dbc)))
    with pytest.raises(RigError, match=r"max_torque_nm = 150.0 N\*m exceeds"):
        B.load_protocol(load_config(rig=rig))


def test_a_dbc_whose_cycle_times_disagree_with_timing_yaml_is_refused(tmp_path):
    dbc = tmp_path / "slow.dbc"
    dbc.write_text(DBC_PATH.read_text().replace('BA_ "GenMsgCycleTime" BO_ 16 1;', 'BA_ "GenMsgCycleTime" BO_ 16 2;'))
    rig = tmp_path / "r.yaml"
    rig.write_text((CONFIG_DIR / "rig.yaml").read_text().replace("../hw/pedal_rig.dbc", str(dbc)))
    with pytest.raises(RigError, match=r"MotorCommand cycle time 2 ms disagrees with control_rate_hz = 1000 Hz"):
        B.load_protocol(load_config(rig=rig))


@pytest.mark.parametrize("name", ["lab", "ci", "ci-vcan"])
def test_rig_configs_load(name):
    cfg = load_config(rig=name)
    assert cfg.files["dbc"].is_file() and cfg.rig is not None


def test_unknown_interface_is_one_rigerror_line():
    cfg = BusConfig(interface="no_such_can", channel="x0")
    with pytest.raises(RigError) as e:
        B.open_bus(cfg, source="config/test.yaml")
    msg = str(e.value)
    assert "\n" not in msg and "no_such_can" in msg and "x0" in msg and "config/test.yaml" in msg


def test_bus_that_cannot_open_is_one_rigerror_line():
    """SocketCAN on a machine without it (or a can0 that is not there)."""
    rig = B.load_rig_config(CONFIG_DIR / "rig.yaml")
    try:
        bus = B.open_bus(rig.bus.model_copy(update={"channel": "bbwnope9"}))
    except RigError as e:
        msg = str(e)
        assert "\n" not in msg and "socketcan" in msg and "bbwnope9" in msg
    else:  # pragma: no cover - a kernel with SocketCAN accepts unknown names only to fail later
        bus.shutdown()
        pytest.fail("opening socketcan channel bbwnope9 should fail")


def test_extra_may_not_repeat_the_main_keys():
    cfg = BusConfig(interface="virtual", channel="t", extra={"channel": "u"})
    with pytest.raises(RigError, match="bus.extra must not repeat channel"):
        B.open_bus(cfg)


def test_extra_kwargs_reach_python_can():
    cfg = BusConfig(interface="virtual", channel="bbw-test", extra={"preserve_timestamps": True})
    with B.open_bus(cfg) as bus:
        assert bus.channel_info.startswith("Virtual bus")


def test_udp_multicast_is_refused_in_the_machines_own_namespace():
    """Refused where multicast could leave the machine; allowed in a loopback-only namespace.
    Both branches assert, so this never skips (CI runs in the machine's own namespace)."""
    rig = B.load_rig_config(CONFIG_DIR / "rig-ci.yaml")
    if B.multicast_stays_local():
        bus = B.open_bus(rig, source="config/rig-ci.yaml")
        bus.shutdown()
        return
    with pytest.raises(RigError) as e:
        B.open_bus(rig, source="config/rig-ci.yaml")
    msg = str(e.value)
    assert "udp_multicast" in msg and "tools/ci-bus run" in msg and "ci-virtual-rig" in msg and "\n" not in msg


def test_ci_rig_config_path():
    assert B.ci_rig_config_path({"BBW_CI_BUS": "vcan"}).name == "rig-ci-vcan.yaml"
    assert B.ci_rig_config_path({"BBW_CI_BUS": "udp_multicast"}).name == "rig-ci.yaml"
    assert str(B.ci_rig_config_path({"BBW_CI_RIG_CONFIG": "/x/y.yaml"})) == "/x/y.yaml"
    with pytest.raises(RigError, match="tools/ci-bus run"):
        B.ci_rig_config_path({})


def test_ci_bus_script_is_executable():
    assert os.access(CI_BUS, os.X_OK)
    r = subprocess.run([str(CI_BUS), "no-such-command"], capture_output=True, text=True, timeout=10)
    assert r.returncode == 2 and "tools/ci-bus setup" in r.stderr


# --------------------------------------------------------------------------- two processes on the ci-bus
_COMMON = """
import json, os, sys, time
from bbw_sim.rig import bus as B
from bbw_sim.config import default_path
from bbw_sim.rig.protocol import RigProtocol, MotorCommand, PedalState
rig = B.load_rig_config(B.ci_rig_config_path())
DBC = default_path("hw", "pedal_rig.dbc")
port = os.environ.get("BBW_TEST_UDP_PORT")
if port and rig.bus.interface == "udp_multicast":
    rig = rig.model_copy(update={"bus": rig.bus.model_copy(update={"extra": {"port": int(port)}})})
bus = B.open_bus(rig)
"""

RIG_ECHO = (
    _COMMON
    + """
proto = RigProtocol.from_dbc(DBC, node="Rig")
rx = proto.receiver()
print("ready", flush=True)
deadline = time.monotonic() + float(sys.argv[1])
seen_enable, done = False, False
try:
    while time.monotonic() < deadline and not done:
        msg = bus.recv(0.1)
        if msg is None:
            continue
        cmd = rx.decode(msg)
        if not isinstance(cmd, MotorCommand):
            continue
        torque = cmd.torque_nm if cmd.enable else 0.0
        bus.send(proto.encode_pedal_state(torque * float(sys.argv[2]), None, motor_enabled=cmd.enable))
        seen_enable |= cmd.enable
        done = seen_enable and not cmd.enable  # the disable frame ends the run
finally:
    bus.shutdown()
print(json.dumps({"counts": rx.counts.as_dict(), "got_disable": done}), flush=True)
"""
)

SIMULATOR = (
    _COMMON
    + """
proto = RigProtocol.from_dbc(DBC, node="Simulator")
rx = proto.receiver()
n, k, hang_guard = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
rtt, bad, missing = [], [], 0
period = 1e-3
t_next = time.monotonic()
def exchange(torque, enable):
    # lock step: wait for this command's reply (the echo answers each command once, in order)
    t0 = time.perf_counter()
    bus.send(proto.encode_motor_command(torque, enable))
    until = time.monotonic() + hang_guard
    while time.monotonic() < until:
        msg = bus.recv(max(0.0, until - time.monotonic()))
        st = rx.decode(msg) if msg is not None else None
        if isinstance(st, PedalState):
            rtt.append((time.perf_counter() - t0) * 1e6)
            return st
    return None
try:
    for i in range(n):
        torque = 0.25 * i  # N*m: 0 .. 75
        st = exchange(torque, True)
        if st is None:
            missing = n - i  # the echo is gone: the rest would each wait the hang guard out
            break
        elif abs(st.stroke_m - torque * k) > 1e-6 or not st.motor_enabled:
            bad.append((i, st.stroke_m, st.motor_enabled))
        t_next += period
        pause = t_next - time.monotonic()
        if pause > 0:
            time.sleep(pause)
    final = exchange(0.0, False)  # the disable frame
finally:
    bus.shutdown()
rtt.sort()
pick = lambda q: round(rtt[min(len(rtt) - 1, int(q * len(rtt)))], 1) if rtt else None
print(json.dumps({
    "missing": missing, "bad": bad[:5], "n_bad": len(bad), "replies": len(rtt),
    "disabled_ack": final is not None and not final.motor_enabled and final.stroke_m == 0.0,
    "rtt_us": {"p50": pick(0.5), "p99": pick(0.99), "max": pick(1.0)},
    "counts": rx.counts.as_dict(),
}), flush=True)
"""
)


def _setup_bus_or_skip() -> str:
    def unavailable(why: str):
        _skip_or_fail(f"test bus unavailable (outside CI this skips): {why}")

    try:
        r = subprocess.run([str(CI_BUS), "setup"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        unavailable(f"tools/ci-bus setup could not run: {exc}")
    if r.returncode != 0:
        detail = "; ".join(line.strip() for line in (r.stderr or r.stdout).strip().splitlines())
        unavailable(f"tools/ci-bus setup exited {r.returncode}: {detail}")
    which = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else "?"
    print(f"\n  {which}")
    return which


def _readline(proc: subprocess.Popen, timeout_s: float) -> str:
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    return proc.stdout.readline().strip() if ready else ""


def test_two_process_round_trip_over_the_ci_bus():
    which = _setup_bus_or_skip()
    env = dict(os.environ, BBW_TEST_UDP_PORT=str(UDP_PORT_BASE + os.getpid() % UDP_PORT_SPAN))
    run = [str(CI_BUS), "run", "--", sys.executable, "-c"]
    echo = subprocess.Popen(
        run + [textwrap.dedent(RIG_ECHO), str(CHILD_TIMEOUT_S), str(STROKE_PER_TORQUE_M_PER_NM)],
        cwd=REPO_ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = _readline(echo, READY_TIMEOUT_S)
        if line != "ready":
            echo.kill()
            _, err = echo.communicate(timeout=5)
            pytest.fail(f"[{which}] rig echo did not start: {line!r} {err.strip()[-500:]}")
        t0 = time.monotonic()
        sim = subprocess.run(
            run
            + [
                textwrap.dedent(SIMULATOR),
                str(ROUND_TRIP_FRAMES),
                str(STROKE_PER_TORQUE_M_PER_NM),
                str(REPLY_HANG_GUARD_S),
            ],
            cwd=REPO_ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=CHILD_TIMEOUT_S,
        )
        elapsed = time.monotonic() - t0
        out, err = echo.communicate(timeout=CHILD_TIMEOUT_S)
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait(5)
    assert sim.returncode == 0, f"[{which}] simulator child failed: {sim.stderr.strip()[-800:]}"
    assert echo.returncode == 0, f"[{which}] rig echo failed: {err.strip()[-800:]}"
    s = json.loads(sim.stdout.strip().splitlines()[-1])
    e = json.loads(out.strip().splitlines()[-1])
    print(
        f"  {ROUND_TRIP_FRAMES} MotorCommand/PedalState exchanges in {elapsed:.2f} s (incl. start-up); "
        f"round trip us {s['rtt_us']}; simulator rx {s['counts']}; rig rx {e['counts']}"
    )
    tag = f"[{which}] sim={s} rig={e}"
    assert s["missing"] == 0 and s["n_bad"] == 0, tag
    assert s["replies"] == ROUND_TRIP_FRAMES + 1, tag
    assert s["disabled_ack"] and e["got_disable"], tag
    assert s["counts"]["rejected"] == 0 and e["counts"]["rejected"] == 0, tag
    assert e["counts"]["accepted"] == ROUND_TRIP_FRAMES + 1, tag


def test_protocol_for_the_virtual_plant_node():
    """The plant plays node Rig: it receives MotorCommand and SimFault and sends RigFault."""
    proto = RigProtocol.from_dbc(DBC_PATH, node=NODE_RIG)
    assert proto.receiver().frame_names == {"MotorCommand", "SimFault", "VisualCue"}


def test_socketcan_gets_kernel_filters_for_the_ids_the_node_receives(monkeypatch):
    """On SocketCAN unrelated frames are filtered in the kernel: the loop never pays for a flood."""
    seen = {}

    def fake_bus(**kwargs):
        seen.update(kwargs)
        return object()

    monkeypatch.setattr(B.can, "Bus", fake_bus)
    cfg = load_config(rig="lab")
    rig = cfg.rig
    proto = B.load_protocol(cfg)
    B.open_bus(rig, receive_ids=proto.receiver().frame_ids)
    ids = sorted(f["can_id"] for f in seen["can_filters"])
    assert ids == sorted(proto.receiver().frame_ids)
    assert all(f["can_mask"] == 0x7FF and f["extended"] is False for f in seen["can_filters"])
    seen.clear()
    B.open_bus(rig.bus.model_copy(update={"interface": "virtual"}), receive_ids=proto.receiver().frame_ids)
    assert "can_filters" not in seen  # software filtering elsewhere: left to our validator
