"""A rig latched for a reason other than its watchdog gets torque back only from the operator
(hw/README.md simulator rule 6), on the CI bus with the plant.

The plant is latched first by a second sender (a process that locks it to one session, then sends a
frame of another), and then sees its watchdog fire when that process stops.  A simulator started
next must not re-arm it by itself: it asks on its terminal, and only Enter gives torque back.
Whether an enable=1 MotorCommand left the simulator before the test pressed Enter is read from the
independent listener (tests/support/buswatch.py), started once the plant is latched: the commands it
recorded up to that moment, a command it missed counted as enable=1, must all be enable=0.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

from buswatch import Listener
from conftest import REPO_ROOT
from test_rig_loop import TRIAL_TIMEOUT_S, _start_plant, _stop, bbw, on_bus, wait_for_event  # noqa: F401

from bbw_sim.io.events import read_events

LATCHER = textwrap.dedent("""
    import sys, time, yaml
    from bbw_sim.config import RigConfig
    from bbw_sim.rig.bus import open_bus
    from bbw_sim.rig.protocol import RigProtocol
    from bbw_sim.rig.protocol.frames import Fault, FaultCode, PedalState
    rig = RigConfig.model_validate(yaml.safe_load(open(sys.argv[1])))
    bus = open_bus(rig)
    a, b = RigProtocol.from_dbc(rig.dbc), RigProtocol.from_dbc(rig.dbc)
    a.session, b.session = 0x1111, 0x2222
    rx = a.receiver()

    def seen(pred, timeout_s):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = bus.recv(0.1)
            frame = rx.decode(msg) if msg is not None else None
            if frame is not None and pred(frame):
                return True
        return False

    # the plant must be up before it can be latched (a loaded machine can take seconds to start it)
    if not seen(lambda f: isinstance(f, PedalState), 30.0):
        sys.exit("the plant sent no PedalState within 30 s")
    for _ in range(200):                 # 0.2 s of disable frames: the rig locks to session a
        bus.send(a.disable_frame()); time.sleep(0.001)
    bus.send(b.disable_frame())          # a second sender: second_sender, latched
    # the latch is read from the plant's own RigFault frames (repeated every 100 ms while latched)
    if not seen(lambda f: isinstance(f, Fault) and f.code == FaultCode.SECOND_SENDER and f.active, 5.0):
        sys.exit("the plant did not report second_sender within 5 s")
    bus.shutdown()                       # silence: the rig's watchdog fires on top of the latch
    print("latched", flush=True)
""")
WAIT_BEFORE_ENTER_S = 1.5  # s the operator takes to press Enter (the simulator must wait)


def _latch_the_plant(rig) -> None:
    p = subprocess.run(
        on_bus(sys.executable, "-c", LATCHER, str(rig)), capture_output=True, text=True, timeout=60, cwd=REPO_ROOT
    )
    assert "latched" in p.stdout, p.stderr


def _trial(rig, out, stdin):
    return subprocess.Popen(
        bbw(
            "trial",
            "--model",
            "2",
            "--situation",
            "gentle-dry",
            "--seed",
            "1",
            "--rig",
            str(rig),
            "--out",
            str(out),
            "--quiet",
            "--display",
            "off",
        ),
        cwd=REPO_ROOT,
        stdin=stdin,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_a_latched_rig_waits_for_the_operators_enter(bus, tmp_path):
    which, rig = bus
    plant = _start_plant(rig)
    out = tmp_path / "t"
    trial = None
    try:
        _latch_the_plant(rig)
        with Listener(rig, tmp_path / "listener.json") as listener:
            trial = _trial(rig, out, subprocess.PIPE)
            wait_for_event(out / "trial.jsonl", "operator_wait", 30)
            time.sleep(WAIT_BEFORE_ENTER_S)
            t_enter = time.time()  # taken before Enter: any enable=1 stamped earlier did not wait for it
            trial.stdin.write("\n")
            trial.stdin.flush()
            wait_for_event(out / "trial.jsonl", "armed", 30)
            time.sleep(0.5)
            _, err = _stop(trial)
            frames = listener.stop()
    finally:
        if trial is not None:
            _stop(trial)
        _stop(plant)
    i_enter = frames.index_at(t_enter)
    before, after = frames.commands_before(i_enter), frames.commands_after(i_enter)
    assert before, f"[{which}] the listener recorded no MotorCommand before Enter"
    assert not any(before), (
        f"[{which}] {before.count(True)} enable=1 MotorCommands (or missed ones) of {len(before)} before the "
        f"operator pressed Enter"
    )
    assert any(after), f"[{which}] torque never came back after Enter"
    assert "press Enter" in err, f"[{which}] the operator was asked: {err}"
    names = [e["event"] for e in read_events(out / "trial.jsonl")]
    assert names.index("operator_wait") < names.index("operator_rearm") < names.index("armed"), f"[{which}] {names}"
    wait = next(e for e in read_events(out / "trial.jsonl") if e["event"] == "operator_wait")
    assert wait["rig_fault"] == "second_sender", f"[{which}] {wait}"


def test_with_no_terminal_a_latched_rig_stops_the_run(bus, tmp_path):
    which, rig = bus
    plant = _start_plant(rig)
    out = tmp_path / "t"
    try:
        _latch_the_plant(rig)
        with Listener(rig, tmp_path / "listener.json") as listener:
            trial = _trial(rig, out, subprocess.DEVNULL)
            _, err = trial.communicate(timeout=TRIAL_TIMEOUT_S)
            frames = listener.stop()
    finally:
        _stop(plant)
    cmds = frames.commands_after(-1)
    assert cmds and not any(cmds), (
        f"[{which}] {cmds.count(True)} enable=1 MotorCommands (or missed ones) of {len(cmds)}"
    )
    ours = [ln for ln in err.strip().splitlines() if not ln.startswith("ci-bus:")]
    assert trial.returncode == 2 and len(ours) == 1, f"[{which}] exit {trial.returncode}: {err}"
    assert "second_sender" in ours[0] and "operator" in ours[0], f"[{which}] {ours[0]}"
