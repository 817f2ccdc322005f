"""The real-time loop over the CI bus against the virtual plant, and rig safety (issue 3).

These run on the test bus of tools/ci-bus (vcan0 where the kernel has it, else
the udp_multicast bus in the bbw-ci network namespace).  Under CI=true they
never skip: a bus that cannot be set up fails them.  Every assertion message
names the bus used.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import CI_BUS, DBC_PATH, REPO_ROOT
from bbw_sim.io.triallog import read_events, read_rows
from bbw_sim.rig.protocol import NODE_RIG, RigProtocol
from bbw_sim.run.replay import check_trial, describe_difference
from bbw_sim.run.simulated import run_trial
from test_replay import edit
from bbw_sim.trial import TrialSpec, load_config

PROTO_RIG = RigProtocol.from_dbc(DBC_PATH, node=NODE_RIG)
TRIAL_TIMEOUT_S = 90.0
WATCHDOG_S = 0.005  # the 5 ms of issue 3 (config/rig*.yaml controller.watchdog_s, plant.yaml watchdog_s)
TICK_S = 0.001
WATCHDOG_TICKS = int(round(WATCHDOG_S / TICK_S))  # ticks within the watchdog: at most one command each
#: ticks of detection beyond the watchdog: both sides measure it from the frame's receive time and
#: check it every tick, so one tick due just before the frame arrived may still run after it
DETECTION_TICKS = 1
#: the simulator's extra tick if its PedalState watchdog ran from the tick that read the frame: 0, since
#: the driver gives the link the offset of the bus's receive stamps (SimulatorLink.stamp_offset_s)
SIM_STAMP_TICKS = 0
KILL_AFTER_S = 4.0  # s of trial before a process is killed (the lead car has not braked yet: t >= 3 s)
FLOOD_RATE_HZ = 10_000
FLOOD_ID = 0x555  # an ID the protocol does not use




def on_bus(*cmd: str) -> list[str]:
    return [str(CI_BUS), "run", "--", *cmd]


def bbw(*args: str) -> list[str]:
    return on_bus(sys.executable, "-m", "bbw_sim.cli", *args)


def wait_for_event(path: Path, name: str, timeout_s: float) -> dict:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if path.exists():
            for line in path.read_text().splitlines():
                try:
                    e = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if e.get("event") == name:
                    return e
        time.sleep(0.05)
    raise AssertionError(f"no '{name}' event in {path} within {timeout_s} s")


def test_trial_over_the_bus_matches_simulated_time(bus, tmp_path):
    which, rig = bus
    out = tmp_path / "rt"
    p = subprocess.run(bbw("trial", "--model", "2", "--situation", "emergency-dry", "--seed", "1", "--rig", str(rig),
                           "--with-plant", "--out", str(out), "--quiet"),
                       capture_output=True, text=True, timeout=TRIAL_TIMEOUT_S, cwd=REPO_ROOT)
    assert p.returncode == 0, f"[{which}] {p.stderr}"
    ev = read_events(out / "trial.jsonl")
    end = ev[-1]
    sim = run_trial(load_config(), TrialSpec(2, "emergency-dry", 1))
    assert end["outcome"] == sim.summary["outcome"], f"[{which}] real-time {end} vs simulated {sim.summary}"
    assert end["abs_cycles"] > 0, f"[{which}]"
    assert end["frames"]["rejected"] == 0, f"[{which}] {end['frames']}"
    assert ev[0]["mode"] == "real-time" and ev[0]["seed"] == 1
    d = read_rows(out / "trial.csv")
    assert np.all(np.abs(d["motor_torque_nm"]) <= load_config().controller.max_torque_nm)
    assert (out / "trial.blf").stat().st_size > 0
    import can

    with can.LogReader(str(out / "trial.blf")) as reader:
        ids = {m.arbitration_id for m, _ in zip(reader, range(5000))}
    assert {0x010, 0x011, 0x030} <= ids, f"[{which}] raw frames logged: {sorted(map(hex, ids))}"
    # replay --check (issue 11): the logged inputs through the core give every column exactly, and the
    # inputs themselves are those of the frames on the bus (trial.blf)
    res = check_trial(out)
    assert set(res.passes) == {"core", "frames"}, f"[{which}] {res.passes.keys()} {res.notes}"
    assert res.exact, f"[{which}] {describe_difference(res)}"
    row = int(np.argmax(d["pedal_stroke_m"]))  # the pedal pressed: the stroke and torque move every tick
    for column, value in (("pedal_stroke_m", repr(float(d["pedal_stroke_m"][row]) + 1e-4)),
                          ("enabled", "0")):
        bad = edit(out, tmp_path / f"edited-{column}", row, column, value)
        name, first = check_trial(bad).first_difference()
        assert (name, first.column, first.first_row) == ("frames", column, row), f"[{which}] {name} {first}"


def _start_plant(rig: Path, log_dir: Path | None = None) -> subprocess.Popen:
    args = ["plant", "--rig", str(rig), "--model", "2", "--seed", "1"]
    if log_dir is not None:
        args += ["--log-dir", str(log_dir)]
    return subprocess.Popen(bbw(*args), cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _start_trial(rig: Path, out: Path, with_plant: bool = False, display: str = "off") -> subprocess.Popen:
    """A gentle-dry trial (about 22 s); the display is off unless asked for (it is tested on its own)."""
    args = ["trial", "--model", "2", "--situation", "gentle-dry", "--seed", "1", "--rig", str(rig), "--out", str(out),
            "--quiet", "--display", display]
    if with_plant:
        args.append("--with-plant")
    return subprocess.Popen(bbw(*args), cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop(proc: subprocess.Popen, sig: int = signal.SIGTERM) -> tuple[str, str]:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()


def test_killing_the_plant_zeroes_the_torque_within_5ms(bus, tmp_path):
    which, rig = bus
    blf = tmp_path / "listener.blf"
    rec = subprocess.Popen(on_bus(sys.executable, "-c", RECORDER, str(rig), str(blf), str(TRIAL_TIMEOUT_S)),
                           cwd=REPO_ROOT, stdout=subprocess.PIPE, text=True)
    plant = trial = None
    try:
        assert rec.stdout.readline().strip() == "ready"
        plant = _start_plant(rig)
        out = tmp_path / "t"
        trial = _start_trial(rig, out)
        wait_for_event(out / "trial.jsonl", "trial", 30)
        time.sleep(KILL_AFTER_S)
        plant.kill()  # SIGKILL: no goodbye frame
        _, err = trial.communicate(timeout=TRIAL_TIMEOUT_S)
    finally:
        for proc in (plant, trial):
            if proc is not None:
                _stop(proc)
        rec.send_signal(signal.SIGTERM)  # the listener finishes its BLF
        _stop(rec)
    assert trial.returncode == 2, f"[{which}] {err}"
    ours = [ln for ln in err.strip().splitlines() if not ln.startswith("ci-bus:")]
    assert len(ours) == 1 and "aborted" in ours[0] and "watchdog" in ours[0], f"[{which}] {err}"
    ev = read_events(out / "trial.jsonl")
    faults = [e for e in ev if e["event"] == "fault"]
    last = faults[-1]
    assert last["reason"] == "pedal_state_watchdog", f"[{which}] {faults}"
    assert ev[-1]["outcome"] == "aborted", f"[{which}] {ev[-1]}"
    d = read_rows(out / "trial.csv")
    age, torque = d["pedal_state_age_s"], d["motor_torque_nm"]
    # the rule, at every tick: a PedalState older than 5 ms means zero torque
    stale = age > WATCHDOG_S
    assert stale.any() and np.all(torque[stale] == 0.0), f"[{which}] torque with a stale PedalState"
    # after the kill the torque is zero from the first tick past 5 ms on, for good
    first = np.flatnonzero(d["t_s"] >= last["t_s"] - 0.5 * TICK_S)[0]  # the CSV rounds t_s to 9 digits
    assert stale[first] and np.all(torque[first:] == 0.0), f"[{which}]"
    assert np.all(age[first:] > WATCHDOG_S), f"[{which}] PedalState came back after the kill?"
    assert last["last_pedal_state_age_s"] == pytest.approx(age[first], abs=1e-6)
    assert np.abs(torque[: max(0, first - 100)]).max() > 0, f"[{which}] the pedal was rendering before the kill"
    # from an independent listener's BLF (kernel receive times), in simulator ticks (one MotorCommand
    # each; frame counts, not the code's own durations): after the last PedalState on the bus, the
    # commands of the ticks within the 5 ms watchdog (WATCHDOG_TICKS), plus one period of detection (a
    # tick begun just before that PedalState arrived that sent its command just after), may still
    # carry enable=1, then only enable=0 (SIM_STAMP_TICKS: see its comment)
    import can

    mc = PROTO_RIG.layout("MotorCommand")
    with can.LogReader(str(blf)) as reader:
        frames = list(reader)
    last_ps = max(i for i, m in enumerate(frames) if m.arbitration_id == 0x011)
    t_last = frames[last_ps].timestamp
    after = [(m.timestamp - t_last, (mc.unpack(m.data) or (None,))[0]) for m in frames[last_ps + 1:]
             if m.arbitration_id == 0x010]
    enabled = [dt for dt, f in after if f is not None and f.enable]
    assert len(after) > 100 and len(enabled) <= WATCHDOG_TICKS + DETECTION_TICKS + SIM_STAMP_TICKS, (
        f"[{which}] enable=1 sent {len(enabled)} times after the last PedalState (at +{enabled} s)")
    assert all(f is not None and not f.enable for _, f in after[len(enabled):]), f"[{which}] enable=1 came back"
    print(f"[{which}] simulator: {len(enabled)} enable=1 commands after the last PedalState on the bus, the last "
          f"{max(enabled, default=0) * 1000:.2f} ms after it (independent listener)")


RECORDER = textwrap.dedent("""
    import signal, sys, time, can, yaml
    from bbw_sim.config import RigConfig
    from bbw_sim.rig.bus import open_bus
    bus = open_bus(RigConfig.model_validate(yaml.safe_load(open(sys.argv[1]))))
    log = can.Logger(sys.argv[2])
    end = [time.monotonic() + float(sys.argv[3])]
    signal.signal(signal.SIGTERM, lambda *_: end.__setitem__(0, 0.0))  # stop cleanly: the BLF is finished
    print("ready", flush=True)
    while time.monotonic() < end[0]:
        m = bus.recv(0.05)
        if m is not None:
            log.on_message_received(m)
    log.stop()
    bus.shutdown()
""")


def test_killing_the_simulator_drops_the_plant_torque_within_5ms(bus, tmp_path):
    which, rig = bus
    plant_log = tmp_path / "plant"
    plant = _start_plant(rig, plant_log)
    out = tmp_path / "t"
    trial = _start_trial(rig, out)
    blf = tmp_path / "listener.blf"
    rec = subprocess.Popen(on_bus(sys.executable, "-c", RECORDER, str(rig), str(blf), str(KILL_AFTER_S + 30)),
                           cwd=REPO_ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert rec.stdout.readline().strip() == "ready"
        wait_for_event(out / "trial.jsonl", "armed", 30)
        time.sleep(KILL_AFTER_S)
        trial.kill()  # SIGKILL: no disable frame, the rig's watchdog is the backstop
        trial.communicate(timeout=30)
        time.sleep(0.5)
        rec.send_signal(signal.SIGTERM)
        rec.communicate(timeout=30)
    finally:
        _stop(trial)
        _stop(rec)
        _, perr = _stop(plant)
    assert plant.returncode == 0, f"[{which}] plant: {perr}"
    d = read_rows(plant_log / "plant.csv")
    age, applied = d["command_age_s"], d["torque_applied_nm"]
    had_torque = np.nonzero(applied != 0.0)[0]
    assert had_torque.size > 1000, f"[{which}] the plant applied torque before the kill"
    stale = age > WATCHDOG_S
    assert np.all(applied[stale] == 0.0), f"[{which}] torque applied with a stale command"
    last_on = had_torque[-1]
    assert age[last_on] <= WATCHDOG_S, f"[{which}]"
    # the command stream really stopped: the age grows past the watchdog and stays there
    assert age[-1] > 0.4, f"[{which}]"
    # from an independent listener's BLF (kernel receive times), in rig ticks (frame counts, not the
    # code's own durations): the rig measures its watchdog from the last command's receive time and
    # checks it every tick, so the ticks that began after that command arrived and still applied
    # torque are those within the 5 ms (WATCHDOG_TICKS of them) plus one period of detection (a tick
    # due just before the command arrived that ran just after it).  A rig tick is its PedalState then
    # its MotorFeedback, back to back; a tick began after the command if its PedalState was recorded
    # after it (so a feedback still in flight from an earlier tick does not count).
    import can

    fb = PROTO_RIG.layout("MotorFeedback")
    with can.LogReader(str(blf)) as reader:
        frames = list(reader)
    last_mc = max(i for i, m in enumerate(frames) if m.arbitration_id == 0x010)
    t_last = frames[last_mc].timestamp
    ticks, pedal_after = [], False  # (time after the last command, torque) of each later rig tick
    for m in frames[last_mc + 1:]:
        if m.arbitration_id == 0x011:
            pedal_after = True
        elif m.arbitration_id == fb.frame_id and pedal_after:
            f = (fb.unpack(m.data) or (None,))[0]
            ticks.append((m.timestamp - t_last, f.torque_applied_nm if f is not None else math.nan))
            pedal_after = False
    on = [dt for dt, tq in ticks if tq != 0.0]
    zero = next(dt for dt, tq in ticks if tq == 0.0)
    assert len(ticks) > 100 and len(on) <= WATCHDOG_TICKS + DETECTION_TICKS, (
        f"[{which}] the rig applied torque in {len(on)} ticks after the last command (at +{on} s)")
    assert all(tq == 0.0 for _, tq in ticks[len(on):]), f"[{which}] torque came back without commands"
    print(f"[{which}] rig: {len(on)} ticks with torque after the last MotorCommand on the bus; first zero "
          f"MotorFeedback {zero * 1000:.2f} ms after it (independent listener)")


FLOODER = textwrap.dedent("""
    import sys, time, can, yaml
    from bbw_sim.config import RigConfig
    from bbw_sim.rig.bus import open_bus
    rig = RigConfig.model_validate(yaml.safe_load(open(sys.argv[1])))
    bus = open_bus(rig)
    rate, seconds = float(sys.argv[2]), float(sys.argv[3])
    msg = can.Message(arbitration_id=int(sys.argv[4]), data=bytes(range(8)), is_extended_id=False)
    burst = 10  # frames per millisecond: 10 kHz, without burning a whole CPU on pacing
    t0 = time.perf_counter(); n = 0
    while time.perf_counter() - t0 < seconds:
        for _ in range(burst):
            bus.send(msg); n += 1
        next_ms = t0 + (n // burst) * 1e-3
        delay = next_ms - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    seconds = time.perf_counter() - t0
    bus.shutdown()
    print(n / seconds)
""")


def test_a_10khz_flood_of_unrelated_frames_does_not_break_the_loop(bus, tmp_path):
    which, rig = bus
    out = tmp_path / "flood"
    trial = _start_trial(rig, out, with_plant=True, display="auto")
    flood = None
    try:
        wait_for_event(out / "trial.jsonl", "trial", 30)
        flood = subprocess.Popen(on_bus(sys.executable, "-c", FLOODER, str(rig), str(FLOOD_RATE_HZ), "6",
                                        str(FLOOD_ID)), cwd=REPO_ROOT, stdout=subprocess.PIPE, text=True)
        fout, _ = flood.communicate(timeout=60)
        _, err = trial.communicate(timeout=TRIAL_TIMEOUT_S)
    finally:
        if flood is not None:
            _stop(flood)
        _stop(trial)
    rate = float(fout.strip().splitlines()[-1])
    print(f"\n  [{which}] flood: {rate:.0f} frames/s for 6 s")  # how hard it pushed depends on the machine's load
    assert rate > 0, f"[{which}] the flooder sent nothing"
    assert trial.returncode == 0, f"[{which}] {err}"
    ev = read_events(out / "trial.jsonl")
    end = ev[-1]
    sim = run_trial(load_config(), TrialSpec(2, "gentle-dry", 1))
    assert end["outcome"] == sim.summary["outcome"], f"[{which}] {end}"
    if "vcan0" not in which:  # on SocketCAN the kernel filters the flood out before the loop sees it
        assert end["frames"]["ignored"] > 0.5 * rate * 6, f"[{which}] the flood did not reach the loop: {end['frames']}"
    counts = end["frames"]
    faults = [e["reason"] for e in ev if e["event"] == "fault"]
    # the flood never makes one of our frames look corrupt; a stale counter can only follow a stall in
    # which 8 or more PedalStates were lost (the socket's buffer overflowed under the flood), and then
    # the watchdog has fired and resynced the counter
    assert counts["bad_checksum"] == counts["bad_length"] == counts["bad_format"] == counts["out_of_range"] == 0, \
        f"[{which}] {counts}"
    assert counts["stale_counter"] == 0 or "pedal_state_watchdog" in faults, f"[{which}] {counts}; faults {faults}"
    timing = end["timing"]
    print(f"  [{which}] ticks missed {timing['ticks_missed']} of {timing['ticks_run']}; faults {faults}")


SNIFFER = textwrap.dedent("""
    import json, sys, time
    from bbw_sim.rig.bus import load_protocol, open_bus
    from bbw_sim.trial import load_config
    cfg = load_config(rig=sys.argv[1])
    bus = open_bus(cfg.rig)
    rx = load_protocol(cfg, node="Rig").receiver()
    end = time.monotonic() + float(sys.argv[2])
    print("ready", flush=True)
    seen = []
    while time.monotonic() < end:
        m = bus.recv(0.05)
        if m is None:
            continue
        f = rx.decode(m)
        name = type(f).__name__
        if name == "MotorCommand":
            seen.append(["MotorCommand", bool(f.enable), f.torque_nm])
        elif name == "Fault":
            seen.append(["Fault", int(f.code), bool(f.active)])
    bus.shutdown()
    print(json.dumps(seen[-50:]))
""")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT], ids=lambda s: s.name)
def test_a_stop_signal_sends_the_disable_frame_before_exit(bus, tmp_path, sig):
    """SIGTERM, and SIGHUP (a closed terminal, a dropped ssh) and SIGQUIT (Ctrl-\\) alike: the last
    MotorCommands on the bus are disable frames, then SimFault shutdown; the log ends with its end event."""
    which, rig = bus
    out = tmp_path / "t"
    trial = _start_trial(rig, out, with_plant=True)
    sniff = None
    try:
        wait_for_event(out / "trial.jsonl", "armed", 30)
        sniff = subprocess.Popen(on_bus(sys.executable, "-c", SNIFFER, str(rig), "5"), cwd=REPO_ROOT,
                                 stdout=subprocess.PIPE, text=True)
        assert sniff.stdout.readline().strip() == "ready"
        time.sleep(1.0)
        trial.send_signal(sig)
        trial.communicate(timeout=30)
        sout, _ = sniff.communicate(timeout=30)
    finally:
        _stop(trial)
        if sniff is not None:
            _stop(sniff)
    seen = json.loads(sout.strip().splitlines()[-1])
    commands = [s for s in seen if s[0] == "MotorCommand"]
    assert commands and commands[-1][1] is False and commands[-1][2] == 0.0, f"[{which}] {seen[-8:]}"
    last_fault = [s for s in seen if s[0] == "Fault"]
    assert last_fault and last_fault[-1][1] == 9 and last_fault[-1][2] is True, f"[{which}] SimFault shutdown: {seen[-8:]}"
    end = read_events(out / "trial.jsonl")[-1]
    assert end["event"] == "end" and end["outcome"] == "interrupted", f"[{which}] {end}"
    assert end["stop_signal"] == sig.name, f"[{which}] {end}"


def test_a_rig_that_never_answers_is_one_line_exit_2(bus, tmp_path):
    which, rig = bus
    p = subprocess.run(bbw("trial", "--model", "1", "--situation", "gentle-dry", "--rig", str(rig), "--display", "off",
                           "--out", str(tmp_path / "o")), capture_output=True, text=True, timeout=60, cwd=REPO_ROOT)
    ours = [ln for ln in p.stderr.strip().splitlines() if not ln.startswith("ci-bus:")]
    assert p.returncode == 2 and len(ours) == 1 and "no PedalState" in ours[0], f"[{which}] {p.stderr}"


PAUSER = textwrap.dedent("""
    import sys
    from pathlib import Path
    from bbw_sim.display.channels import DisplayEvent, EventKind
    from bbw_sim.run.live import LiveDriver
    from bbw_sim.trial import TrialSpec, load_config

    class ScriptedDisplay:
        '''Stands in for the display process: the subject presses P at 1 s and again at 2 s.'''
        estop = None

        def __init__(self):
            self.polls = 0
            self.events = self
            self.messages = []

        def poll(self):
            self.polls += 1
            return [DisplayEvent(EventKind.PAUSE, 0, 0, 0.0)] if self.polls in (20, 40) else []

        def publish(self, sim, t, estop, trial=0, message=0):
            self.messages.append(message)

        def alive(self):
            return True

    d = ScriptedDisplay()
    cfg = load_config(rig=sys.argv[1])
    rep = LiveDriver(cfg, with_plant=True, display=d).run([TrialSpec(2, "emergency-dry", 1)],
                                                         lambda i, s: Path(sys.argv[2]))
    print(rep.trials[-1].outcome, 3 in d.messages)
""")


def test_pause_key_freezes_the_trial_with_the_motor_off(bus, tmp_path):
    which, rig = bus
    out = tmp_path / "p"
    p = subprocess.run(on_bus(sys.executable, "-c", PAUSER, str(rig), str(out)), capture_output=True, text=True,
                       timeout=TRIAL_TIMEOUT_S, cwd=REPO_ROOT)
    assert p.returncode == 0, f"[{which}] {p.stderr}"
    outcome, banner = p.stdout.split()
    assert outcome == run_trial(load_config(), TrialSpec(2, "emergency-dry", 1)).summary["outcome"]
    assert banner == "True", f"[{which}] the pause banner was not shown"
    ev = read_events(out / "trial.jsonl")
    names = [e["event"] for e in ev]
    assert names.count("pause") == 1 and names.count("resume") == 1, f"[{which}] {names}"
    pause = next(e for e in ev if e["event"] == "pause")
    resume = next(e for e in ev if e["event"] == "resume")
    assert resume["t_s"] - pause["t_s"] < 0.01  # the trial clock stood still while paused
    t = read_rows(out / "trial.csv")["t_s"]
    assert np.allclose(np.diff(t), TICK_S), f"[{which}] the trial time has a gap"
    import can

    enables = []
    with can.LogReader(str(out / "trial.blf")) as reader:
        for m in reader:
            if m.arbitration_id == 0x010 and not m.is_rx:
                enables.append(bool(m.data[2] & 1))
    runs = np.diff(np.flatnonzero(np.diff(np.r_[1, np.array(enables, int), 1]) != 0))
    assert runs.size and runs.max() >= 900, f"[{which}] no second of disabled motor commands while paused"
    res = check_trial(out)  # replay --check: a pause steps no tick, so the paused trial replays exactly
    assert res.exact and "frames" in res.passes, f"[{which}] {describe_difference(res)} {res.notes}"


DYING = textwrap.dedent("""
    import multiprocessing, sys
    from pathlib import Path
    from bbw_sim.run.live import LiveDriver
    from bbw_sim.trial import TrialSpec, load_config

    class DyingDisplay:
        '''A display process that dies 1 s into the trial (the subject loses the E-stop key).'''
        estop = None

        def __init__(self):
            self.checks = 0
            self.events = self

        def poll(self):
            return []

        def publish(self, sim, t, estop, trial=0, message=0):
            pass

        def alive(self):
            self.checks += 1
            return self.checks < 10

    def kill_writer(link):
        if link.sim.world.w.x_m > 30.0:  # about 1 s into the trial
            for p in multiprocessing.active_children():
                if p.name == "bbw-log-writer":
                    p.kill()

    what = sys.argv[3]
    cfg = load_config(rig=sys.argv[1])
    kw = {"display": DyingDisplay()} if what == "display" else {"on_tick": kill_writer}
    rep = LiveDriver(cfg, with_plant=True, **kw).run([TrialSpec(2, "gentle-dry", 1)], lambda i, s: Path(sys.argv[2]))
    print(rep.aborted, rep.stats.ticks_run)
""")


@pytest.mark.parametrize("what, reason", [("display", "display_died"), ("writer", "log_writer_died")])
def test_a_dead_display_or_log_writer_stops_the_trial(bus, tmp_path, what, reason):
    """No E-stop key or no logging: the trial stops (disable frame), keeping what was logged."""
    which, rig = bus
    out = tmp_path / what
    p = subprocess.run(on_bus(sys.executable, "-c", DYING, str(rig), str(out), what), capture_output=True, text=True,
                       timeout=TRIAL_TIMEOUT_S, cwd=REPO_ROOT)
    assert p.returncode == 0, f"[{which}] {p.stderr}"
    aborted, ticks = p.stdout.split()
    assert aborted == reason, f"[{which}] {p.stdout}"
    assert int(ticks) < 5000, f"[{which}] the trial ran on for {ticks} ticks"
    rows = read_rows(out / "trial.csv")["t_s"]
    assert rows.size > 500, f"[{which}] what was logged before is kept"
