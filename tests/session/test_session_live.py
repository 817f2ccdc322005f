"""A real-time session on the CI bus against the virtual plant: the simulated subject on
the bus, each trial with its own plant process and seed, the session layout as in simulated time."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import textwrap

from conftest import CI_BUS, REPO_ROOT

from bbw_sim.io.marker import check_complete

TINY = textwrap.dedent("""\
    name: tiny
    description: two real-time trials for CI
    break_s: 300
    estimate: {rating_prompt_s: 4.0, trial_setup_s: 1.0}
    practice:
      models: [2]
      situations: [emergency-dry]
      simulated_trials: 0
      ask_road: false
    experiments:
      - name: awareness
        models: [2, 4]
        situations: [emergency-dry]
        repeats: 1
        ask_road: true
        target_minutes: 1
""")
SESSION_TIMEOUT_S = 300


def test_a_real_time_session_with_the_plant(bus, tmp_path):
    which, rig = bus
    proto = tmp_path / "tiny.yaml"
    proto.write_text(TINY)
    out = tmp_path / "logs"
    p = subprocess.run(
        [
            str(CI_BUS),
            "run",
            "--",
            sys.executable,
            "-m",
            "bbw_sim.cli",
            "session",
            "--subject",
            "3",
            "--protocol",
            str(proto),
            "--rig",
            str(rig),
            "--with-plant",
            "--display",
            "off",
            "--out",
            str(out),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=SESSION_TIMEOUT_S,
        cwd=REPO_ROOT,
    )
    assert p.returncode == 0, f"[{which}] {p.stderr}"
    ses = out / "sub-3" / "ses-01"
    info = json.loads((ses / "session.json").read_text())
    assert info["status"] == "complete" and info["mode"] == "real-time" and info["with_plant"], f"[{which}]"
    with open(ses / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["model"] for r in sorted(rows, key=lambda r: int(r["trial"]))] in (["2", "4"], ["4", "2"])
    for r in rows:
        folder = ses / r["folder"]
        assert check_complete(folder) is None, f"[{which}] {r['folder']}"
        assert (folder / "trial.blf").stat().st_size > 0, f"[{which}]"
        assert r["outcome"] == "stopped" and 1 <= int(r["response"]) <= 5, f"[{which}] {r}"
        ev = [json.loads(line) for line in (folder / "trial.jsonl").read_text().splitlines()]
        assert ev[0]["mode"] == "real-time" and ev[0]["seed"] == int(r["seed"]), f"[{which}]"
