"""The experimenter's live monitor on the CI bus against the virtual plant:
its UDP JSON stream, read by a listener inside the bus's network namespace (tools/ci-bus runs every
command there, so 127.0.0.1 is that namespace's loopback), and the real-time warnings on the terminal.
Counts and values, never durations."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time

import numpy as np
from conftest import CI_BUS, DBC_PATH, REPO_ROOT
from test_monitor import IMPOSSIBLE_CPU, impossible_cpu_rig

from bbw_sim.io.triallog import read_rows
from bbw_sim.phases import Phase
from bbw_sim.rig.protocol import NODE_RIG, RigProtocol
from bbw_sim.timebase.live.link import FAULT_NUMBERS
from bbw_sim.timebase.live.monitor import KEYS, STATE_ARMING, STATE_IDLE, STATE_NAMES, STATE_RUNNING

TRIAL_TIMEOUT_S = 120
SESSION_TIMEOUT_S = 300
READY_TIMEOUT_S = 60  # s, for the listener to bind (a bound, not an assertion)
PER_SECOND = 5  # datagrams per second of trial at least ("several"; the loop writes 20)
#: keys every datagram of a running trial has (a running trial knows all its values)
RUNNING_KEYS = set(KEYS)

#: the listener: binds a free port of 127.0.0.1 in the namespace, writes its number to READY, then each
#: datagram as a line of OUT until the STOP file exists
LISTENER = textwrap.dedent("""\
    import os, socket, sys
    out, ready, stop = sys.argv[1], sys.argv[2], sys.argv[3]
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.2)
    with open(ready + ".tmp", "w") as f:
        f.write(str(s.getsockname()[1]))
    os.rename(ready + ".tmp", ready)
    with open(out, "wb") as f:
        while not os.path.exists(stop):
            try:
                data, _ = s.recvfrom(65536)
            except socket.timeout:
                continue
            f.write(data.replace(b"\\n", b" ") + b"\\n")
            f.flush()
""")


def on_bus(*cmd: str) -> list[str]:
    return [str(CI_BUS), "run", "--", *cmd]


class Listener:
    def __init__(self, tmp_path) -> None:
        self.port = 0
        self.script = tmp_path / "listener.py"
        self.script.write_text(LISTENER)
        self.out, self.ready, self.stop_file = tmp_path / "got.jsonl", tmp_path / "ready", tmp_path / "stop"

    def __enter__(self) -> Listener:
        self.proc = subprocess.Popen(
            on_bus(sys.executable, str(self.script), str(self.out), str(self.ready), str(self.stop_file)),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not self.ready.exists():
            assert self.proc.poll() is None, f"the listener died: {self.proc.communicate()}"
            assert time.monotonic() < deadline, "the listener never bound its port"
            time.sleep(0.05)
        self.port = int(self.ready.read_text())
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_file.touch()
        try:
            self.proc.wait(READY_TIMEOUT_S)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()

    def datagrams(self) -> list[dict]:
        def no_nan(c: str) -> float:
            raise AssertionError(f"{c} in a datagram: not JSON")

        return [json.loads(line, parse_constant=no_nan) for line in self.out.read_text().splitlines()]


def bbw(*args: str) -> list[str]:
    return on_bus(sys.executable, "-m", "bbw_sim.cli", *args)


def check_stream(got: list[dict], which: str) -> list[dict]:
    """What every stream must be: known keys, t_s strictly increasing, codes valid; the running part."""
    assert got, f"[{which}] no datagram arrived"
    for d in got:
        assert set(d) <= set(KEYS), f"[{which}] unknown keys {set(d) - set(KEYS)}"
        assert {"t_s", "trial_t_s", "trial", "state", "phase", "fault", "rig_fault", "overruns"} <= set(d), d
        assert d["state"] in STATE_NAMES and d["phase"] in {int(p) for p in Phase}, d
        assert d["fault"] in FAULT_NUMBERS.values(), d
    t = [d["t_s"] for d in got]
    assert all(b > a for a, b in zip(t, t[1:])), f"[{which}] t_s not increasing"
    running = [d for d in got if d["state"] == STATE_RUNNING]
    assert running, f"[{which}] no datagram of a running trial"
    for d in running:
        assert set(d) == RUNNING_KEYS, f"[{which}] missing {RUNNING_KEYS - set(d)}"
    return running


def test_a_trial_streams_its_live_monitor_as_udp_json(bus, tmp_path):
    which, rig = bus
    out = tmp_path / "rt"
    with Listener(tmp_path) as ear:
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
                "--display",
                "off",
                "--out",
                str(out),
                "--monitor-udp",
                f"127.0.0.1:{ear.port}",
            ),
            capture_output=True,
            text=True,
            timeout=TRIAL_TIMEOUT_S,
            cwd=REPO_ROOT,
        )
    assert p.returncode == 0, f"[{which}] {p.stderr}"
    got = ear.datagrams()
    running = check_stream(got, which)
    assert got[0]["state"] == STATE_ARMING and got[-1]["state"] == STATE_IDLE, f"[{which}] {got[0]} ... {got[-1]}"
    assert {d["trial"] for d in got} == {1}
    overruns = [d["overruns"] for d in got]
    assert overruns == sorted(overruns), f"[{which}] overruns count the run so far: never fewer"
    rows = read_rows(out / "trial.csv")
    trial_s = float(rows["t_s"][-1])
    assert len(running) >= PER_SECOND * trial_s, f"[{which}] {len(running)} datagrams in {trial_s:.1f} s of trial"
    lo, hi = RigProtocol.from_dbc(DBC_PATH, node=NODE_RIG).signal_range("PedalState", "stroke_m")
    seen_phases = set()
    for d in running:
        assert lo * 1000 <= d["stroke_mm"] <= hi * 1000, d
        # what the monitor shows is what the loop logged at that tick
        k = int(round(d["trial_t_s"] / 1e-3))
        assert rows["t_s"][k] == d["trial_t_s"] or abs(rows["t_s"][k] - d["trial_t_s"]) < 1e-9, (k, d)
        assert np.isclose(rows["pedal_stroke_m"][k] * 1000, d["stroke_mm"], rtol=1e-7, atol=1e-9), (k, d)
        assert np.isclose(rows["motor_torque_nm"][k], d["torque_cmd_nm"], rtol=1e-7, atol=1e-9), (k, d)
        assert d["lateness_us"] >= 0 and d["pedal_state_age_ms"] >= 0
        seen_phases.add(d["phase"])
    assert {int(Phase.FOLLOWING), int(Phase.BRAKING)} <= seen_phases, f"[{which}] phases {seen_phases}"
    assert max(d["stroke_mm"] for d in running) > 10, f"[{which}] the simulated subject never braked?"
    assert "Traceback" not in p.stderr


from test_session_live import TINY  # noqa: E402 - the same two-trial protocol


def test_a_session_streams_all_its_trials_on_one_time_axis(bus, tmp_path):
    which, rig = bus
    proto = tmp_path / "tiny.yaml"
    proto.write_text(TINY)
    with Listener(tmp_path) as ear:
        p = subprocess.run(
            bbw(
                "session",
                "--subject",
                "5",
                "--protocol",
                str(proto),
                "--rig",
                str(rig),
                "--with-plant",
                "--display",
                "off",
                "--out",
                str(tmp_path / "logs"),
                "--quiet",
                "--monitor-udp",
                f"127.0.0.1:{ear.port}",
            ),
            capture_output=True,
            text=True,
            timeout=SESSION_TIMEOUT_S,
            cwd=REPO_ROOT,
        )
    assert p.returncode == 0, f"[{which}] {p.stderr}"
    got = ear.datagrams()
    running = check_stream(got, which)  # t_s increases across the trials: one monitor for the session
    assert {d["trial"] for d in running} == {1, 2}, f"[{which}] the plan's trials are numbered 1 and 2"
    firsts = [next(i for i, d in enumerate(got) if d["trial"] == n) for n in (1, 2)]
    assert firsts[0] < firsts[1] and got[firsts[1]]["trial_t_s"] == 0.0  # trial time restarts, t_s goes on


def test_refused_real_time_measures_are_warned_on_the_terminal_before_the_trial(bus, tmp_path):
    which, _ = bus
    out = tmp_path / "rt"
    rig = impossible_cpu_rig(tmp_path, base=bus[1])  # this module's bus, the loop pinned to no CPU there is
    p = subprocess.run(
        bbw(
            "trial",
            "--model",
            "2",
            "--situation",
            "emergency-dry",
            "--rig",
            str(rig),
            "--with-plant",
            "--display",
            "off",
            "--out",
            str(out),
            "--quiet",
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=TRIAL_TIMEOUT_S,
        cwd=REPO_ROOT,
    )
    assert p.returncode == 0, f"[{which}] {p.stdout}"
    lines = p.stdout.splitlines()
    warned = [
        i
        for i, line in enumerate(lines)
        if line.startswith("bbw-sim: warning: real time: CPU affinity") and str(IMPOSSIBLE_CPU) in line
    ]
    outcome = [i for i, line in enumerate(lines) if line.startswith("model 2 emergency-dry")]
    assert len(warned) == 1 and outcome and warned[0] < outcome[0], f"[{which}] {p.stdout}"
    ev = [json.loads(line) for line in (out / "trial.jsonl").read_text().splitlines()]
    assert [e for e in ev if e["event"] == "realtime_warning" and "CPU affinity" in e["text"]], f"[{which}]"
