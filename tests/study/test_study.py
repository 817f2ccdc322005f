"""``bbw-sim study``: a virtual replication end to end, one core with ``bbw-sim trial``,
Dask against in-process, kill -9 and resume, a lost worker, bad input.

Nothing here is timed: the machine that runs the tests is busy; ``make bench-study`` measures."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO_ROOT

from bbw_sim.analysis.study import AGREES, DIFFERS, NA, PAPER_CLAIMS, PAPER_TABLE1, SAME_DIRECTION
from bbw_sim.io.marker import check_complete
from bbw_sim.io.triallog import read_rows
from bbw_sim.study.subjects import subjects_of

#: 1 practice trial, then Models 2 and 4 in both emergencies with the road question: 5 trials a driver.
SHORT = textwrap.dedent("""\
    name: short
    description: a short protocol for the study tests
    break_s: 300
    estimate: {rating_prompt_s: 4.0, trial_setup_s: 1.0}
    practice:
      models: [2]
      situations: [emergency-dry]
      simulated_trials: 1
      ask_road: false
    experiments:
      - name: phase-plane
        description: emergencies on both roads, the road question after each
        models: [2, 4]
        situations: [emergency-dry, emergency-wet]
        repeats: 1
        ask_road: true
        target_minutes: 1
""")
SHORT_TRIALS = 5
SEED = "5"
RUN_TIMEOUT_S = 900  # s, a generous bound on one study command (the machine is busy); never an assertion
POLL_S = 0.02  # s, how often a test looks at the study's folders while it runs
WORKER_EXIT_S = 60  # s, a generous bound on a pool worker's death after its study's (never an assertion)
VERDICTS = {AGREES, SAME_DIRECTION, DIFFERS, NA}
REL_TOL = 1e-9  # a study's trial equals the trial run alone to this, relative


def bbw(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "bbw_sim.cli", *args],
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
        cwd=REPO_ROOT,
    )


def study_args(out: Path, protocol: Path, drivers: int, *extra: str) -> list[str]:
    return [
        "study",
        "--drivers",
        str(drivers),
        "--seed",
        SEED,
        "--out",
        str(out),
        "--protocol",
        str(protocol),
        "--quiet",
        *extra,
    ]


def sessions(out: Path) -> Path:
    return out / "sessions"


def ses(out: Path, label: str) -> Path:
    return sessions(out) / f"sub-{label}" / "ses-01"


def summary_rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "summary.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def short(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("protocol") / "short.yaml"
    p.write_text(SHORT)
    return p


@pytest.fixture(scope="module")
def inproc(tmp_path_factory, short) -> Path:
    """The reference: 2 drivers, in this process (--workers 1)."""
    out = tmp_path_factory.mktemp("inproc") / "study"
    p = bbw(*study_args(out, short, 2, "--workers", "1"))
    assert p.returncode == 0, p.stderr
    return out


@pytest.fixture(scope="module")
def on_dask(tmp_path_factory, short) -> Path:
    """3 drivers on a dask.distributed LocalCluster of two workers, one driver per chunk."""
    out = tmp_path_factory.mktemp("dask") / "study"
    p = bbw(*study_args(out, short, 3, "--dask", "local", "--workers", "2", "--chunk-size", "1"))
    assert p.returncode == 0, p.stderr
    return out


def test_the_drivers_seeds_come_from_the_study_seed_alone():
    two, three = subjects_of(5, 2), subjects_of(5, 3)
    assert three[:2] == two  # driver k does not depend on how many drivers the study has
    assert len({d.index for d in three}) == 3 and all(d.index >= 1 for d in three)  # drawn, never the mean driver
    assert all(0 <= d.seed < 2**63 for d in three) and subjects_of(6, 2) != two


def test_a_study_of_two_drivers_writes_sessions_logs_the_analysis_and_the_comparison(inproc, tmp_path):
    info = json.loads((inproc / "study.json").read_text())
    assert info["status"] == "complete" and info["drivers"] == 2 and info["seed"] == int(SEED)
    subjects = {s["subject"]: s for s in info["subjects"]}
    assert set(subjects) == {"001", "002"}
    for label, s in subjects.items():
        folder = ses(inproc, label)
        si = json.loads((folder / "session.json").read_text())
        assert si["status"] == "complete" and si["simulated_driver"] == s["simulated_driver"]
        assert si["seed"] == s["session_seed"]
        rows = summary_rows(folder)
        assert [int(r["trial"]) for r in rows] == list(range(SHORT_TRIALS))
        assert {int(r["driver"]) for r in rows} == {s["simulated_driver"]}
        for r in rows:
            assert check_complete(folder / r["folder"]) is None, r["folder"]
    with open(sessions(inproc) / "participants.tsv", newline="") as f:
        parts = list(csv.DictReader(f, delimiter="\t"))
    assert [p["participant_id"] for p in parts] == ["sub-001", "sub-002"]
    assert all(float(p["leg_stiffness_n_per_m"]) > 0 and p["simulated_driver"] for p in parts)
    assert not (inproc / ".staging").exists()
    an = inproc / "analysis"
    for name in (
        "table1.csv",
        "table1.md",
        "fig12_phase_planes.png",
        "fig13_road_awareness.png",
        "fig14_situation_adaptation.png",
        "report.html",
        "comparison.csv",
        "comparison.md",
    ):
        assert (an / name).is_file() and (an / name).stat().st_size > 0, name
    assert "Against the paper" in (an / "report.html").read_text()
    with open(an / "comparison.csv", newline="") as f:
        effects = list(csv.DictReader(f))
    assert len(effects) == len(PAPER_TABLE1) + 4 + len(PAPER_CLAIMS)
    assert {e["verdict"] for e in effects} <= VERDICTS and all(e["source"].startswith("Park (2005)") for e in effects)
    # the study drew Fig. 12 from the phase planes its sessions handed back; read from the logs, it is the same
    p = bbw("analyze", str(sessions(inproc)), "--out", str(tmp_path / "all"))
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "all" / "fig12_phase_planes.png").read_bytes() == (an / "fig12_phase_planes.png").read_bytes()
    assert (tmp_path / "all" / "table1.csv").read_bytes() == (an / "table1.csv").read_bytes()
    # any one of the sessions is an ordinary session: analyze and replay --check work on it
    p = bbw("analyze", str(ses(inproc, "002")), "--out", str(tmp_path / "one"))
    assert p.returncode == 0, p.stderr
    p = bbw("replay", str(ses(inproc, "002")), "--trial", "3", "--check", "--quiet")
    assert p.returncode == 0, p.stdout + p.stderr


def test_a_trial_picked_from_the_study_is_the_trial_run_alone(inproc, tmp_path):
    row = summary_rows(ses(inproc, "002"))[3]
    alone = tmp_path / "alone"
    p = bbw(
        "trial",
        "--model",
        row["model"],
        "--situation",
        row["situation"],
        "--seed",
        row["seed"],
        "--driver",
        row["driver"],
        "--out",
        str(alone),
        "--quiet",
        "--log-format",
        "parquet",
    )  # the study's log format
    assert p.returncode == 0, p.stderr
    assert (ses(inproc, "002") / row["folder"] / "trial.parquet").is_file() and (alone / "trial.parquet").is_file()
    ours, theirs = read_rows(ses(inproc, "002") / row["folder"] / "trial.csv"), read_rows(alone / "trial.csv")
    assert list(ours) == list(theirs)
    for c in ours:
        a, b = np.asarray(ours[c], float), np.asarray(theirs[c], float)
        assert a.shape == b.shape, c
        assert np.allclose(a, b, rtol=REL_TOL, atol=0.0, equal_nan=True), c


def test_the_dask_local_cluster_gives_the_in_process_study(inproc, on_dask):
    for label in ("001", "002"):
        assert (ses(on_dask, label) / "summary.csv").read_bytes() == (ses(inproc, label) / "summary.csv").read_bytes()
    ref = json.loads((inproc / "study.json").read_text())["subjects"]
    assert json.loads((on_dask / "study.json").read_text())["subjects"][:2] == ref


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            out += [int(c) for c in open(f"/proc/{pid}/task/{task}/children").read().split()]
    except OSError:
        pass
    return out


def _cmdline(pid: int) -> bytes:
    try:
        return open(f"/proc/{pid}/cmdline", "rb").read()
    except OSError:
        return b""


def _stat(pid: int) -> list[bytes]:
    """/proc/PID/stat's fields after the command name (which may hold spaces and parentheses): state, ppid, ..."""
    return open(f"/proc/{pid}/stat", "rb").read().rsplit(b")", 1)[1].split()


def _parent(pid: int) -> int:
    return int(_stat(pid)[1])


def _pool_workers(pid: int) -> list[int]:
    """The study's pool worker processes: its spawned children, or the children of its worker server."""
    out: list[int] = []
    for c in _children(pid):
        if b"spawn_main" in _cmdline(c):
            out.append(c)
        elif b"multiprocessing.forkserver" in _cmdline(c):
            out += _children(c)
    return out


def _alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie has ended)."""
    try:
        return _stat(pid)[0] != b"Z"
    except OSError:
        return False


def _stamp(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_ino, st.st_mtime_ns


def test_kill_9_mid_study_then_the_same_command_resumes_without_redoing_finished_drivers(on_dask, short, tmp_path):
    out = tmp_path / "study"
    args = study_args(out, short, 3, "--workers", "2")
    proc = subprocess.Popen(
        [sys.executable, "-m", "bbw_sim.cli", *args],
        cwd=REPO_ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    labels = ("001", "002", "003")
    try:
        end = time.monotonic() + RUN_TIMEOUT_S
        while time.monotonic() < end and proc.poll() is None:
            done = [lb for lb in labels if (ses(out, lb) / "session.json").exists()]
            if done and len(done) < len(labels):
                break
            time.sleep(POLL_S)
        assert proc.poll() is None, "the study ended before it could be killed"
        workers = _pool_workers(proc.pid)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert workers, "no pool worker seen"
    end = time.monotonic() + WORKER_EXIT_S  # no worker outlives the study's process (it would go on writing)
    while time.monotonic() < end and any(_alive(w) for w in workers):
        time.sleep(POLL_S)
    assert not [w for w in workers if _alive(w)], "a pool worker outlived the study"
    finished = {
        lb: {n: _stamp(ses(out, lb) / n) for n in ("session.json", "summary.csv")}
        for lb in labels
        if (ses(out, lb) / "session.json").exists()
    }
    assert 0 < len(finished) < len(labels)
    p = bbw(*args)  # the same command again: the study goes on
    assert p.returncode == 0, p.stderr
    assert f"{len(finished)} finished before" in p.stdout
    for lb, stamps in finished.items():  # the finished drivers were not touched
        assert {n: _stamp(ses(out, lb) / n) for n in stamps} == stamps, lb
    events = [json.loads(line) for line in (out / "study.jsonl").read_text().splitlines()]
    resumed = max(i for i, e in enumerate(events) if e["event"] == "resume")
    after = {e["subject"]: e["status"] for e in events[resumed:] if e["event"] == "driver"}
    assert after == {lb: "skipped" if lb in finished else "done" for lb in labels}
    for lb in labels:  # and the study is the one that ran unbroken, on Dask
        assert (ses(out, lb) / "summary.csv").read_bytes() == (ses(on_dask, lb) / "summary.csv").read_bytes(), lb


def test_a_worker_process_that_dies_has_its_chunk_run_again(inproc, short, tmp_path):
    out = tmp_path / "study"
    proc = subprocess.Popen(
        [sys.executable, "-m", "bbw_sim.cli", *study_args(out, short, 2, "--workers", "2")],
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    killed = server = None
    try:
        end = time.monotonic() + RUN_TIMEOUT_S
        while time.monotonic() < end and proc.poll() is None and killed is None:
            if any((out / ".staging").glob("*/sub-*/ses-01/trial-*/trial.complete.json")):
                workers = _pool_workers(proc.pid)
                if workers:
                    killed = workers[0]
                    server = _cmdline(_parent(killed))
                    os.kill(killed, signal.SIGKILL)
            time.sleep(POLL_S)
        stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert killed is not None, "no worker process to kill"
    if sys.platform.startswith("linux"):  # forked from the warmed-up server (bbw_sim.study.workers), not spawned
        assert b"multiprocessing.forkserver" in server, server
    assert proc.returncode == 0, stderr
    assert "a worker process died" in stderr
    for label in ("001", "002"):
        assert (ses(out, label) / "summary.csv").read_bytes() == (ses(inproc, label) / "summary.csv").read_bytes()


#: case -> (drivers, the --vary YAML or None, other options, what the one line says)
BAD_INPUT = {
    "no-drivers": (0, None, [], "argument --drivers: bad number '0': a whole number from 1 up"),  # argparse's
    "negative-drivers": (-2, None, [], "argument --drivers: bad number '-2'"),
    "too-many": (10**7, None, [], "at most"),
    # the park2005 protocol's logs for 100 000 drivers: some 30 TB (x2 margin), more than a disk here
    "disk": (100_000, None, ["--protocol", "park2005"], "of logs"),
    "unknown-key": (
        1,
        "driver:\n  leg:\n    stifness_n_per_m: {mean: 1500}\n",
        [],
        "unknown key 'driver.leg.stifness_n_per_m'",
    ),
    "unknown-part": (1, "drivers: {}\n", [], "unknown key 'drivers'"),
    "negative-leg-stiffness": (
        1,
        "driver:\n  leg:\n    stiffness_n_per_m: {mean: -1000, min: -2000}\n",
        [],
        "driver.leg.stiffness_n_per_m",
    ),
    "negative-contact-stiffness": (
        1,
        "driver:\n  contact:\n    stiffness_n_per_m: -30000\n",
        [],
        "driver.contact.stiffness_n_per_m",
    ),
    "bad-dask": (1, None, ["--dask", "my-cluster"], "--dask"),
    "unreachable-dask": (1, None, ["--dask", "tcp://127.0.0.1:1"], "no Dask scheduler answers"),  # port 1: nobody
}


@pytest.mark.parametrize("case", sorted(BAD_INPUT))
def test_bad_input_is_one_line_and_exit_2(case, short, tmp_path):
    drivers, vary, extra, want = BAD_INPUT[case]
    out = tmp_path / "study"
    if vary is not None:
        (tmp_path / "vary.yaml").write_text(vary)
        extra = ["--vary", str(tmp_path / "vary.yaml")]
    p = bbw(*study_args(out, short, drivers), *extra)  # a later --protocol wins
    assert p.returncode == 2, p.stdout + p.stderr
    lines = p.stderr.strip().splitlines()
    # refused by run_study ("bbw-sim: error: ..."), or by argparse ("bbw-sim study: error: argument ...")
    assert len(lines) == 1 and lines[0].startswith(("bbw-sim: error:", "bbw-sim study: error:")), p.stderr
    assert want in lines[0], p.stderr
    assert not out.exists()  # refused before anything was written


def test_a_study_too_large_for_its_disk_is_refused_before_it_starts(short, small_disk):
    out = small_disk / "study"
    p = bbw(*study_args(out, short, 2))
    assert p.returncode == 2 and "of logs" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not out.exists()


def test_another_study_in_the_same_folder_is_refused(inproc, short):
    p = bbw(*study_args(inproc, short, 2, "--workers", "1", "--seed", "6"))
    assert p.returncode == 2 and "holds another study" in p.stderr, p.stderr


def test_the_study_benchmark_prints_its_figures(short, tmp_path):
    """make bench-study (small here): it runs to the end and prints each figure the README quotes;
    the values are this machine's and never asserted."""
    from bbw_sim.rt.procstat import usable_cpus

    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "bbw_sim.bench.study",
            "--drivers",
            "2",
            "--one-core-drivers",
            "1",
            "--protocol",
            str(short),
            "--keep",
            str(tmp_path / "bench"),
        ],
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
        cwd=REPO_ROOT,
        env={**os.environ, "COLUMNS": "200"},
    )
    assert p.returncode == 0, p.stderr
    text = p.stdout + p.stderr
    for figure in (
        "one trial alone: trial-steps/s",
        "study on one core",
        f"study on {usable_cpus()} cores",
        "2-driver study: wall time",
        "CPU per trial-step: core",
    ):
        assert figure in text, (figure, text[-2000:])
    assert (tmp_path / "bench" / "all-cores" / "analysis" / "report.html").is_file()


def test_workers_come_from_the_server_only_while_the_environment_is_the_one_it_started_with(monkeypatch):
    from bbw_sim.study import workers as studyworkers

    studyworkers.start()
    if not sys.platform.startswith("linux"):  # the worker server is Linux's; elsewhere workers are spawned
        assert studyworkers.context().get_start_method() == "spawn"
        return
    assert studyworkers.context().get_start_method() == "forkserver"
    monkeypatch.setenv("BBW_SIM_JIT", "0")  # a worker forked from the server would not see this
    assert studyworkers.context().get_start_method() == "spawn"
    monkeypatch.undo()
    assert studyworkers.context().get_start_method() == "forkserver"


GC_IN_A_WORKER = textwrap.dedent("""\
    import gc
    from concurrent.futures import ProcessPoolExecutor
    from bbw_sim.study import workers as studyworkers

    studyworkers.start()
    ctx = studyworkers.context()
    with ProcessPoolExecutor(1, mp_context=ctx) as pool:
        print(ctx.get_start_method(), pool.submit(gc.isenabled).result(), pool.submit(gc.get_freeze_count).result())
""")


def test_a_worker_forked_from_the_server_has_the_cycle_collector_on():
    """The server warms up with Python's cycle collector off (studyworkers_preload); a worker runs drivers for as
    long as the study lasts and must collect its garbage.  Asked of a real worker, over the pool, in a process of
    its own (here the server would have pytest's environment of another test, and the pool would spawn)."""
    p = subprocess.run(
        [sys.executable, "-c", GC_IN_A_WORKER], capture_output=True, text=True, timeout=RUN_TIMEOUT_S, cwd=REPO_ROOT
    )
    assert p.returncode == 0, p.stderr
    method, enabled, frozen = p.stdout.split()
    if not sys.platform.startswith("linux"):  # no server elsewhere: spawned workers, never warmed up
        assert method == "spawn"
        return
    assert (method, enabled) == ("forkserver", "True")
    assert int(frozen) > 0  # and the warm-up's objects are the server's, frozen: shared with the worker, not copied


CRASHING_SERVER = textwrap.dedent("""\
    import sys
    from bbw_sim.study import workers as studyworkers
    from bbw_sim.cli import main

    studyworkers.PRELOAD = "crashing_preload"  # the server dies while it warms up, as in a crash loading a cache
    sys.exit(main(sys.argv[1:]))
""")


def test_a_workers_server_that_dies_warming_up_leaves_the_workers_to_start_on_their_own(inproc, short, tmp_path):
    (tmp_path / "crashing_preload.py").write_text("import os\nos._exit(1)\n")
    out = tmp_path / "study"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(REPO_ROOT)])}
    p = subprocess.run(
        [sys.executable, "-c", CRASHING_SERVER, *study_args(out, short, 2, "--workers", "2")],
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
        cwd=REPO_ROOT,
        env=env,
    )
    assert p.returncode == 0, p.stderr
    if sys.platform.startswith("linux"):  # (elsewhere there is no server: spawned workers from the start)
        assert "the workers' server failed" in p.stderr and "Traceback" not in p.stderr, p.stderr
    for label in ("001", "002"):
        assert (ses(out, label) / "summary.csv").read_bytes() == (ses(inproc, label) / "summary.csv").read_bytes()
