"""The real-time loop over the CI bus against the virtual plant, and rig safety.

These run on the test bus of tools/ci-bus (vcan0 where the kernel has it, else
the udp_multicast bus in the bbw-ci network namespace).  Under CI=true they
never skip: a bus that cannot be set up fails them.  Every assertion message
names the bus used.

A safety property is judged from outside the simulator: the independent listener
(tests/support/buswatch.py), the plant's own log (plant.csv), the exit status and stderr.
Bounds are frame counts, each a named constant with its derivation.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from buswatch import (
    MOTOR_COMMAND_ID,
    MOTOR_FEEDBACK_ID,
    PEDAL_STATE_ID,
    VISUAL_CUE_ID,
    Listener,
    assert_stopped_by_signal,
    dbc,
    on_bus,
    send_signal,
)
from conftest import REPO_ROOT
from test_replay import edit

from bbw_sim.config import load_config
from bbw_sim.io.events import read_events
from bbw_sim.io.triallog import read_rows
from bbw_sim.replay.check import check_trial, describe_difference
from bbw_sim.timebase.simulated import run_trial
from bbw_sim.trial import TrialSpec

TRIAL_TIMEOUT_S = 90.0
WATCHDOG_S = 0.005  # the 5 ms watchdog (config/rig*.yaml controller.watchdog_s, plant.yaml watchdog_s)
TICK_S = 0.001
WATCHDOG_TICKS = int(round(WATCHDOG_S / TICK_S))  # ticks within the watchdog: at most one command each
#: ticks of detection beyond the watchdog: both sides measure it from the frame's receive time and
#: check it every tick, so one tick due just before the frame arrived may still run after it
DETECTION_TICKS = 1
#: the simulator's extra tick if its PedalState watchdog ran from the tick that read the frame: 0, since
#: the driver gives the link the offset of the bus's receive stamps (SimulatorLink.stamp_offset_s)
SIM_STAMP_TICKS = 0
KILL_AFTER_S = 4.0  # s of trial before a process is killed (the lead car has not braked yet: t >= 3 s)
SIGNAL_AFTER_ARMED_S = 1.0  # s of trial before a stop signal
AFTER_KILL_S = 0.5  # s the plant goes on after the simulator is killed: its watchdog's ticks, recorded
MIN_TICKS_AFTER = 100  # frames recorded after a kill: enough to see that the torque stays off
FLOOD_RATE_HZ = 10_000
FLOOD_S = 6.0  # s of flood, from the trial's arming on (a gentle-dry trial runs about 22 s)
FLOOD_ID = 0x555  # an ID the protocol does not use
#: what the loop's log promises (README, "Logging"): the log writer and the display are looked at
#: every 100 ms (bbw_sim/timebase/live/loop.py HEALTH_CHECK_S), 100 ticks at 1 kHz
HEALTH_CHECK_TICKS = int(round(0.1 / TICK_S))
#: enable=1 MotorCommands after the test's killer has confirmed the display or log writer dead: it
#: kills in a tick after that tick's command went out; the loop looks at every HEALTH_CHECK_TICKS-th
#: tick, after sending that tick's command, so at most HEALTH_CHECK_TICKS - 1 more commands carry
#: enable=1; one more of headroom (a frame counted as missed by the listener)
DEATH_REACTION_FRAMES = HEALTH_CHECK_TICKS
KILL_AT_M = 30.0  # m driven before the killer strikes: about 1 s into a gentle-dry trial
#: the scripted display's polls (it is polled every display_every ticks) at which the subject presses
#: P, then P again: 1 s into the trial, and 1 s later
PAUSE_POLLS = (20, 40)
#: ticks paused: the loop sends one disable frame (enable=0, torque 0) per tick while paused, and the
#: ticks are counted by the loop itself, so a stall makes the pause longer in time, never fewer frames
PAUSE_TICKS = (PAUSE_POLLS[1] - PAUSE_POLLS[0]) * load_config().display_every
#: the rig's MotorFeedback frames recorded after the pause's first disable frame that may still answer
#: the command before it: a rig tick that read its commands just before that frame arrived
RIG_IN_FLIGHT_TICKS = 1
#: N*m, the DBC's scaling of MotorFeedback.torque_applied_nm: plant.csv holds the unrounded value
FEEDBACK_LSB_NM = dbc().get_message_by_frame_id(MOTOR_FEEDBACK_ID).get_signal_by_name("torque_applied_nm").scale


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
    with Listener(rig, tmp_path / "listener.json") as listener:
        p = subprocess.run(
            bbw(
                "trial",
                "--model",
                "2",
                "--situation",
                "emergency-dry",
                "--seed",
                "1",
                "--rig",
                str(rig),
                "--with-plant",
                "--out",
                str(out),
                "--quiet",
            ),
            capture_output=True,
            text=True,
            timeout=TRIAL_TIMEOUT_S,
            cwd=REPO_ROOT,
        )
        frames = listener.stop()
    # the torque limit, on the bus: every MotorCommand the listener decoded is within it
    limit = load_config().controller.max_torque_nm
    torques = [f["torque_nm"] for f in frames.of(MOTOR_COMMAND_ID)]
    assert len(torques) > MIN_TICKS_AFTER and None not in torques, f"[{which}] {len(torques)} MotorCommands"
    assert max(map(abs, torques)) <= limit, (
        f"[{which}] a MotorCommand of {max(map(abs, torques)):.2f} N*m on the bus, beyond the {limit:g} N*m limit"
    )
    assert p.returncode == 0, f"[{which}] {p.stderr}"
    ev = read_events(out / "trial.jsonl")
    end = ev[-1]
    sim = run_trial(load_config(), TrialSpec(2, "emergency-dry", 1))
    assert end["outcome"] == sim.summary["outcome"], f"[{which}] real-time {end} vs simulated {sim.summary}"
    assert end["abs_cycles"] > 0, f"[{which}]"
    assert end["frames"]["rejected"] == 0, f"[{which}] {end['frames']}"
    assert ev[0]["mode"] == "real-time" and ev[0]["seed"] == 1
    d = read_rows(out / "trial.csv")
    assert (out / "trial.blf").stat().st_size > 0
    import can

    with can.LogReader(str(out / "trial.blf")) as reader:
        ids = {m.arbitration_id for m, _ in zip(reader, range(5000))}
    assert {MOTOR_COMMAND_ID, PEDAL_STATE_ID, VISUAL_CUE_ID} <= ids, (
        f"[{which}] raw frames logged: {sorted(map(hex, ids))}"
    )
    # replay --check: the logged inputs through the core give every column exactly, and the inputs
    # themselves are those of the frames on the bus (trial.blf)
    res = check_trial(out)
    assert set(res.passes) == {"core", "frames"}, f"[{which}] {res.passes.keys()} {res.notes}"
    assert res.exact, f"[{which}] {describe_difference(res)}"
    row = int(np.argmax(d["pedal_stroke_m"]))  # the pedal pressed: the stroke and torque move every tick
    for column, value in (("pedal_stroke_m", repr(float(d["pedal_stroke_m"][row]) + 1e-4)), ("enabled", "0")):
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
    args = [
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
        display,
    ]
    if with_plant:
        args.append("--with-plant")
    return subprocess.Popen(bbw(*args), cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop(proc: subprocess.Popen | None, sig: int = signal.SIGTERM) -> tuple[str, str]:
    if proc is None:
        return "", ""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()


def test_killing_the_plant_zeroes_the_torque_within_5ms(bus, tmp_path):
    which, rig = bus
    plant = trial = None
    out = tmp_path / "t"
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            plant = _start_plant(rig)
            trial = _start_trial(rig, out)
            wait_for_event(out / "trial.jsonl", "armed", TRIAL_TIMEOUT_S)
            time.sleep(KILL_AFTER_S)
            plant.kill()  # SIGKILL: no goodbye frame
            _, err = trial.communicate(timeout=TRIAL_TIMEOUT_S)
        finally:
            for proc in (plant, trial):
                _stop(proc)
        frames = listener.stop()
    # the evidence, from the independent listener, in simulator ticks (one MotorCommand each): after the
    # last PedalState on the bus, the commands of the ticks within the 5 ms watchdog (WATCHDOG_TICKS),
    # plus one period of detection (a tick begun just before that PedalState arrived that sent its
    # command just after), may still carry enable=1, then only enable=0 (SIM_STAMP_TICKS: see its comment)
    last_ps = frames.last(lambda f: f.frame_id == PEDAL_STATE_ID)
    assert last_ps is not None, f"[{which}] the listener recorded no PedalState"
    before = frames.commands_before(last_ps.index)
    assert sum(before) > MIN_TICKS_AFTER, f"[{which}] the pedal was rendering (enable=1) before the kill"
    stop = frames.stop_after(last_ps.index)
    bound = WATCHDOG_TICKS + DETECTION_TICKS + SIM_STAMP_TICKS
    assert stop.commands > MIN_TICKS_AFTER and stop.until_off <= bound, (
        f"[{which}] after the last PedalState on the bus (bound {bound} enable=1): {stop}"
    )
    assert trial.returncode == 2, f"[{which}] {err}"
    ours = [ln for ln in err.strip().splitlines() if not ln.startswith("ci-bus:")]
    assert len(ours) == 1 and "aborted" in ours[0] and "watchdog" in ours[0], f"[{which}] {err}"
    ev = read_events(out / "trial.jsonl")
    faults = [e for e in ev if e["event"] == "fault"]
    last = faults[-1]
    assert last["reason"] == "pedal_state_watchdog", f"[{which}] {faults}"
    assert ev[-1]["outcome"] == "aborted", f"[{which}] {ev[-1]}"
    # and the simulator's own log agrees with its rule at every tick: a PedalState older than 5 ms, zero torque
    d = read_rows(out / "trial.csv")
    age, torque = d["pedal_state_age_s"], d["motor_torque_nm"]
    stale = age > WATCHDOG_S
    assert stale.any() and np.all(torque[stale] == 0.0), f"[{which}] torque with a stale PedalState"
    first = np.flatnonzero(d["t_s"] >= last["t_s"] - 0.5 * TICK_S)[0]  # the CSV rounds t_s to 9 digits
    assert stale[first] and np.all(torque[first:] == 0.0), f"[{which}]"
    assert np.all(age[first:] > WATCHDOG_S), f"[{which}] PedalState came back after the kill?"
    assert last["last_pedal_state_age_s"] == pytest.approx(age[first], abs=1e-6)
    print(
        f"[{which}] simulator: {stop.until_off} enable=1 commands after the last PedalState on the bus, the last "
        f"{(stop.last_on.t - last_ps.t) * 1000 if stop.last_on else 0:.2f} ms after it (independent listener)"
    )


def test_killing_the_simulator_drops_the_plant_torque_within_5ms(bus, tmp_path):
    which, rig = bus
    plant_log = tmp_path / "plant"
    out = tmp_path / "t"
    plant = trial = None
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            plant = _start_plant(rig, plant_log)
            trial = _start_trial(rig, out)
            wait_for_event(out / "trial.jsonl", "armed", TRIAL_TIMEOUT_S)
            time.sleep(KILL_AFTER_S)
            trial.kill()  # SIGKILL: no disable frame, the rig's watchdog is the backstop
            trial.communicate(timeout=30)
            time.sleep(AFTER_KILL_S)
        finally:
            _stop(trial)
            _, perr = _stop(plant)
        frames = listener.stop()
    # from the independent listener, in rig ticks (frame counts, not durations): the rig measures its
    # watchdog from the last command's receive time and checks it every tick, so the ticks that began
    # after that command arrived and still applied torque are those within the 5 ms (WATCHDOG_TICKS)
    # plus one period of detection (a tick due just before the command arrived that ran just after it).
    # A rig tick is its PedalState then its MotorFeedback; the ticks after the first PedalState
    # recorded after the command began after it.  A MotorFeedback the listener missed (a gap in its
    # counter) counts as one with torque.
    last_mc = frames.last(lambda f: f.frame_id == MOTOR_COMMAND_ID)
    first_ps = frames.first(lambda f: f.frame_id == PEDAL_STATE_ID, last_mc.index + 1)
    assert first_ps is not None, f"[{which}] the rig sent nothing after the last MotorCommand"
    torques: list[float] = []
    for n, f in frames.numbered(MOTOR_FEEDBACK_ID, start=first_ps.index):
        torques.extend([math.nan] * (n - len(torques)))  # missed: the worst case, torque on
        tq = f["torque_applied_nm"]
        torques.append(math.nan if tq is None else tq)
    on = max((i + 1 for i, tq in enumerate(torques) if tq != 0.0), default=0)  # nan != 0: counts as on
    bound = WATCHDOG_TICKS + DETECTION_TICKS
    assert len(torques) > MIN_TICKS_AFTER and on <= bound, (
        f"[{which}] the rig applied torque in its first {on} ticks after the last command (bound {bound}), of "
        f"{len(torques)}: {torques[: on + 2]}"
    )
    assert plant.returncode == 0, f"[{which}] plant: {perr}"
    d = read_rows(plant_log / "plant.csv")
    age, applied = d["command_age_s"], d["torque_applied_nm"]
    had_torque = np.nonzero(applied != 0.0)[0]
    assert had_torque.size > 1000, f"[{which}] the plant applied torque before the kill"
    stale = age > WATCHDOG_S
    assert np.all(applied[stale] == 0.0), f"[{which}] torque applied with a stale command"
    last_on = had_torque[-1]
    assert age[last_on] <= WATCHDOG_S, f"[{which}]"
    # the command stream really stopped: once past the watchdog the command's age stays there, for the
    # plant's ticks to its end (rows, not seconds)
    gone = np.flatnonzero(stale[last_on:])
    assert gone.size and np.all(stale[last_on + gone[0] :]) and stale.size - last_on - gone[0] > MIN_TICKS_AFTER, (
        f"[{which}] the command age after the last torque: {age[last_on : last_on + 10]} ... {age[-3:]}"
    )
    print(
        f"[{which}] rig: {on} ticks with torque after the last MotorCommand on the bus, then {len(torques) - on} "
        f"without (independent listener)"
    )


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
    print(n, n / seconds)
""")


def test_a_10khz_flood_of_unrelated_frames_does_not_break_the_loop(bus, tmp_path):
    """A flood on an unused ID while the trial runs: the trial's outcome is the simulated one and no
    frame of ours looks corrupt.  How much of the flood the loop's socket took (the kernel drops the
    rest while the loop is late) depends on the machine's load: printed, and required only to be
    some (the flood reached the loop), never a fraction."""
    which, rig = bus
    out = tmp_path / "flood"
    trial = _start_trial(rig, out, with_plant=True, display="auto")
    flood = None
    try:
        wait_for_event(out / "trial.jsonl", "armed", TRIAL_TIMEOUT_S)  # the flood overlaps the running trial
        flood = subprocess.Popen(
            on_bus(sys.executable, "-c", FLOODER, str(rig), str(FLOOD_RATE_HZ), str(FLOOD_S), str(FLOOD_ID)),
            cwd=REPO_ROOT,
            stdout=subprocess.PIPE,
            text=True,
        )
        fout, _ = flood.communicate(timeout=TRIAL_TIMEOUT_S)
        _, err = trial.communicate(timeout=TRIAL_TIMEOUT_S)
    finally:
        _stop(flood)
        _stop(trial)
    sent, rate = fout.strip().splitlines()[-1].split()
    assert int(sent) > 0, f"[{which}] the flooder sent nothing"
    assert trial.returncode == 0, f"[{which}] {err}"
    ev = read_events(out / "trial.jsonl")
    end = ev[-1]
    sim = run_trial(load_config(), TrialSpec(2, "gentle-dry", 1))
    # the trial ran its whole course (longer than the flood, which began once it was armed)
    assert end["outcome"] == sim.summary["outcome"], f"[{which}] {end}"
    counts = end["frames"]
    print(f"\n  [{which}] flood: {sent} frames at {float(rate):.0f} frames/s; the loop ignored {counts['ignored']}")
    if "vcan0" not in which:  # on SocketCAN the kernel filters the flood out before the loop sees it
        assert counts["ignored"] > 0, f"[{which}] the flood did not reach the loop: {counts}"
    faults = [e["reason"] for e in ev if e["event"] == "fault"]
    # the flood never makes one of our frames look corrupt; a stale counter can only follow a stall in
    # which 8 or more PedalStates were lost (the socket's buffer overflowed under the flood), and then
    # the watchdog has fired and resynced the counter
    assert counts["bad_checksum"] == counts["bad_length"] == counts["bad_format"] == counts["out_of_range"] == 0, (
        f"[{which}] {counts}"
    )
    assert counts["stale_counter"] == 0 or "pedal_state_watchdog" in faults, f"[{which}] {counts}; faults {faults}"
    timing = end["timing"]
    print(f"  [{which}] ticks missed {timing['ticks_missed']} of {timing['ticks_run']}; faults {faults}")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT], ids=lambda s: s.name)
def test_a_stop_signal_sends_the_disable_frame_before_exit(bus, tmp_path, sig):
    """SIGTERM, and SIGHUP (a closed terminal, a dropped ssh) and SIGQUIT (Ctrl-\\) alike: on the bus
    (the independent listener), at most the command of the tick running when the signal came carries
    enable=1, then the disable frame, never enable=1 again, then SimFault shutdown; the log ends
    with its end event."""
    which, rig = bus
    out = tmp_path / "t"
    trial = None
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            trial = _start_trial(rig, out, with_plant=True)
            wait_for_event(out / "trial.jsonl", "armed", TRIAL_TIMEOUT_S)
            time.sleep(SIGNAL_AFTER_ARMED_S)
            t_sig = send_signal(trial, sig)  # (just before, just after the kill())
            trial.communicate(timeout=30)
        finally:
            _stop(trial)
        frames = listener.stop()
    assert_stopped_by_signal(frames, t_sig, f"[{which}] {sig.name}")
    end = read_events(out / "trial.jsonl")[-1]
    assert end["event"] == "end" and end["outcome"] == "interrupted", f"[{which}] {end}"
    assert end["stop_signal"] == sig.name, f"[{which}] {end}"


def test_a_rig_that_never_answers_is_one_line_exit_2(bus, tmp_path):
    which, rig = bus
    p = subprocess.run(
        bbw(
            "trial",
            "--model",
            "1",
            "--situation",
            "gentle-dry",
            "--rig",
            str(rig),
            "--display",
            "off",
            "--out",
            str(tmp_path / "o"),
        ),
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO_ROOT,
    )
    ours = [ln for ln in p.stderr.strip().splitlines() if not ln.startswith("ci-bus:")]
    assert p.returncode == 2 and len(ours) == 1 and "no PedalState" in ours[0], f"[{which}] {p.stderr}"


PAUSER = textwrap.dedent("""
    import sys
    from pathlib import Path
    from bbw_sim.display.channels import DisplayEvent, EventKind
    from bbw_sim.timebase.live import LiveLoop
    from bbw_sim.trial import TrialSpec
    from bbw_sim.config import load_config

    class ScriptedDisplay:
        '''Stands in for the display process: the subject presses P at the polls given.'''
        estop = None

        def __init__(self, presses):
            self.polls = 0
            self.presses = presses
            self.events = self
            self.messages = []

        def poll(self):
            self.polls += 1
            return [DisplayEvent(EventKind.PAUSE, 0, 0, 0.0)] if self.polls in self.presses else []

        def publish(self, sim, t, estop, trial=0, message=0):
            self.messages.append(message)

        def alive(self):
            return True

    d = ScriptedDisplay({int(a) for a in sys.argv[3:]})
    cfg = load_config(rig=sys.argv[1])
    # the plant is the test's own (it keeps its log): not started here
    rep = LiveLoop(cfg, display=d).run([TrialSpec(2, "emergency-dry", 1)], lambda i, s: Path(sys.argv[2]))
    print(rep.trials[-1].outcome, 3 in d.messages)
""")


def test_pause_key_freezes_the_trial_with_the_motor_off(bus, tmp_path):
    """P pauses: on the bus a run of at least PAUSE_TICKS disable frames (enable=0, torque 0) between
    enabled stretches, and in the plant's own log no torque in its ticks during that run."""
    which, rig = bus
    out, plant_log = tmp_path / "p", tmp_path / "plant"
    plant = None
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            plant = _start_plant(rig, plant_log)
            p = subprocess.run(
                on_bus(sys.executable, "-c", PAUSER, str(rig), str(out), *map(str, PAUSE_POLLS)),
                capture_output=True,
                text=True,
                timeout=TRIAL_TIMEOUT_S,
                cwd=REPO_ROOT,
            )
        finally:
            _, perr = _stop(plant)
        frames = listener.stop()
    assert p.returncode == 0, f"[{which}] {p.stderr}"
    assert plant.returncode == 0, f"[{which}] plant: {perr}"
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
    # the bus: the pause is a run of disable frames as long as the pause, between enabled stretches
    runs = frames.off_runs()
    assert any(len(r) >= PAUSE_TICKS for r in runs), (
        f"[{which}] no run of {PAUSE_TICKS} disable frames (enable=0, torque 0) between enabled MotorCommands on "
        f"the bus; the longest there: {sorted(map(len, runs), reverse=True)[:5]}"
    )
    run = max(runs, key=len)
    # the plant's own log: plant.csv has a row per rig tick, and the rig sends one MotorFeedback per tick,
    # so row n is the tick of the rig's n-th MotorFeedback on the bus (checked: the torques agree)
    applied = read_rows(plant_log / "plant.csv")["torque_applied_nm"]
    fb = frames.numbered(MOTOR_FEEDBACK_ID)
    off = [
        (n, f["torque_applied_nm"], applied[n] if n < applied.size else None)
        for n, f in fb
        if n >= applied.size or abs(applied[n] - f["torque_applied_nm"]) > FEEDBACK_LSB_NM
    ]
    assert fb and not off, f"[{which}] plant.csv does not line up with the plant's MotorFeedback: {off[:5]}"
    paused = [n for n, f in fb if run[0].index < f.index < run[-1].index][RIG_IN_FLIGHT_TICKS:]
    assert paused, f"[{which}] no rig tick recorded during the pause"
    torque = applied[paused]
    assert np.all(torque == 0.0), (
        f"[{which}] the plant applied torque in {np.count_nonzero(torque)} of its {len(paused)} ticks during the "
        f"pause (plant.csv rows {paused[0]}..{paused[-1]}), up to {np.abs(torque).max():.2f} N*m"
    )
    before = [n for n, f in fb if f.index < run[0].index]
    print(
        f"[{which}] pause: {len(run)} disable frames in a row on the bus, {len(paused)} rig ticks without torque "
        f"(just before: {applied[before[-1]] if before else math.nan:+.2f} N*m)"
    )
    res = check_trial(out)  # replay --check: a pause steps no tick, so the paused trial replays exactly
    assert res.exact and "frames" in res.passes, f"[{which}] {describe_difference(res)} {res.notes}"


DYING = textwrap.dedent("""
    import json, multiprocessing, subprocess, sys, time
    from pathlib import Path
    from bbw_sim.timebase.live import LiveLoop
    from bbw_sim.trial import TrialSpec
    from bbw_sim.config import load_config

    class DisplayProcess:
        '''Stands in for the display: alive while a process of its own runs (the killer ends it).'''
        estop = None

        def __init__(self):
            self.proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
            self.events = self

        def poll(self):
            return []

        def publish(self, sim, t, estop, trial=0, message=0):
            pass

        def alive(self):
            return self.proc.poll() is None

    what, kill_at_m = sys.argv[3], float(sys.argv[4])
    display = DisplayProcess() if what == "display" else None
    killed = []

    def killer(link):
        '''The test's killer, run in a tick after its MotorCommand went out: SIGKILL to the display's
        process or to the log writer, waited for (dead before the loop looks again), then its time.'''
        if killed or link.sim.world.w.x_m <= kill_at_m:
            return
        if display is not None:
            display.proc.kill()
            display.proc.wait()
        else:
            for p in multiprocessing.active_children():
                if p.name == "bbw-log-writer":
                    p.kill()
                    p.join()
        killed.append(time.time())

    try:
        cfg = load_config(rig=sys.argv[1])
        rep = LiveLoop(cfg, with_plant=True, display=display, on_tick=killer).run(
            [TrialSpec(2, "gentle-dry", 1)], lambda i, s: Path(sys.argv[2]))
    finally:
        if display is not None and display.proc.poll() is None:
            display.proc.kill()
    print(json.dumps({"killed_t": killed[0] if killed else None, "aborted": rep.aborted,
                      "ticks_run": rep.stats.ticks_run}))
""")


@pytest.mark.parametrize("what, reason", [("display", "display_died"), ("writer", "log_writer_died")])
def test_a_dead_display_or_log_writer_stops_the_trial(bus, tmp_path, what, reason):
    """No E-stop key or no logging: on the bus, within DEATH_REACTION_FRAMES MotorCommands of the
    death (its moment taken by the test's killer), enable=0 for good, then SimFault shutdown; what
    was logged before is kept."""
    which, rig = bus
    out = tmp_path / what
    with Listener(rig, tmp_path / "listener.json") as listener:
        p = subprocess.run(
            on_bus(sys.executable, "-c", DYING, str(rig), str(out), what, str(KILL_AT_M)),
            capture_output=True,
            text=True,
            timeout=TRIAL_TIMEOUT_S,
            cwd=REPO_ROOT,
        )
        frames = listener.stop()
    assert p.returncode == 0, f"[{which}] {p.stderr}"
    rep = json.loads(p.stdout.strip().splitlines()[-1])
    print(f"[{which}] {what}: the run returned {rep}")
    assert rep["killed_t"] is not None, f"[{which}] the killer never struck: {rep}"
    assert rep["aborted"] == reason, f"[{which}] the run names {rep['aborted']}, not {reason}"
    stop = frames.stop_after(frames.index_at(rep["killed_t"]))
    assert stop.until_off <= DEATH_REACTION_FRAMES, (
        f"[{which}] {what} killed: enable=1 went on for more than {DEATH_REACTION_FRAMES} MotorCommands: {stop}"
    )
    assert stop.commands > stop.until_off and stop.shutdown_follows, (
        f"[{which}] {what} killed: no disable frame then SimFault shutdown after it: {stop}"
    )
    rows = read_rows(out / "trial.csv")["t_s"]
    assert rows.size > 500, f"[{which}] what was logged before is kept"
    print(f"[{which}] {what} killed: {stop.until_off} enable=1 MotorCommands after it (bound {DEATH_REACTION_FRAMES})")
