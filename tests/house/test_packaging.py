"""A normal, non-editable install runs from any folder: defaults inside the package, --version, init.

Builds the wheel from this checkout (pip wheel, build isolation from the package index),
installs it with --no-deps into a temporary folder and runs the installed ``bbw-sim``
script from another temporary folder, with the checkout nowhere on the path.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

BUILD_TIMEOUT_S = 300


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(bin folder, environment) of bbw-sim installed from a wheel into a private folder."""
    wheels = tmp_path_factory.mktemp("wheels")
    target = tmp_path_factory.mktemp("site")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(REPO)],
        capture_output=True,
        text=True,
        timeout=BUILD_TIMEOUT_S,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = wheels.glob("bbw_sim-*.whl")
    inst = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
        capture_output=True,
        text=True,
        timeout=BUILD_TIMEOUT_S,
    )
    assert inst.returncode == 0, inst.stderr[-2000:]
    env = dict(os.environ, PYTHONPATH=str(target))
    return target, env


def run(installed, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    target, env = installed
    return subprocess.run(
        [sys.executable, str(target / "bin" / "bbw-sim"), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_the_installed_package_is_the_one_that_runs(installed, tmp_path):
    target, env = installed
    p = subprocess.run(
        [sys.executable, "-c", "import bbw_sim; print(bbw_sim.__file__)"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0 and Path(p.stdout.strip()).is_relative_to(target), p.stdout + p.stderr


def test_version(installed, tmp_path):
    from bbw_sim import __version__

    p = run(installed, tmp_path, "--version")
    assert p.returncode == 0 and p.stdout.strip() == f"bbw-sim {__version__}", p.stdout + p.stderr


def test_a_trial_runs_from_any_folder_on_the_packaged_defaults(installed, tmp_path):
    p = run(
        installed,
        tmp_path,
        "trial",
        "--model",
        "4",
        "--situation",
        "emergency-wet",
        "--seed",
        "1",
        "--out",
        "t1",
        "--quiet",
    )
    assert p.returncode == 0, p.stderr
    assert "model 4 emergency-wet seed 1" in p.stdout
    assert (tmp_path / "t1" / "trial.csv").stat().st_size > 0 and (tmp_path / "t1" / "trial.jsonl").exists()


def test_init_makes_an_editable_lab_folder_that_the_run_reads(installed, tmp_path):
    p = run(installed, tmp_path, "init", "lab")
    assert p.returncode == 0, p.stderr
    for rel in (
        "config/vehicle.yaml",
        "config/timing.yaml",
        "config/controller.yaml",
        "config/rig.yaml",
        "scenarios/paper.yaml",
        "hw/pedal_rig.dbc",
    ):
        assert (tmp_path / "lab" / rel).is_file(), rel
    # an edit in the lab folder is what the run uses: a longer headway -> a larger initial gap
    sc = tmp_path / "lab" / "scenarios" / "paper.yaml"
    sc.write_text(sc.read_text().replace("headway_s: 2.0 ", "headway_s: 3.0 "))
    p = run(
        installed,
        tmp_path,
        "--config-dir",
        "lab/config",
        "--scenario",
        str(sc),
        "trial",
        "--model",
        "1",
        "--situation",
        "gentle-dry",
        "--out",
        "t2",
        "--quiet",
    )
    assert p.returncode == 0, p.stderr
    import json

    meta = json.loads((tmp_path / "t2" / "trial.jsonl").read_text().splitlines()[0])
    assert meta["initial_gap_m"] == pytest.approx(3.0 * 27.7778)
    assert set(meta["config_sha256"]) >= {"vehicle", "timing", "controller", "scenario"}
    # never overwrites: a second init into the same folder is one line, exit 2
    again = run(installed, tmp_path, "init", "lab")
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1 and "already exists" in again.stderr


def test_the_lab_rig_config_finds_its_dbc_beside_it(installed, tmp_path):
    """The rig file's dbc path is relative to its own folder: a lab rig uses the lab's DBC."""
    assert run(installed, tmp_path, "init", "lab").returncode == 0
    (tmp_path / "lab" / "hw" / "pedal_rig.dbc").unlink()
    p = run(
        installed,
        tmp_path,
        "trial",
        "--model",
        "1",
        "--situation",
        "gentle-dry",
        "--display",
        "off",
        "--rig",
        "lab/config/rig.yaml",
        "--out",
        "t3",
    )
    assert p.returncode == 2 and "DBC not found" in p.stderr and str(Path("lab") / "hw" / "pedal_rig.dbc") in p.stderr


def test_pyproject_lists_every_code_package_and_the_defaults():
    """``[tool.setuptools] packages`` is an explicit list (the defaults are mapped packages): it must hold
    every folder of the package with an ``__init__.py``, and the three data packages of the defaults."""
    import tomllib

    from bbw_sim.config.files import DEFAULT_FILES

    tool = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    code = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "bbw_sim").rglob("__init__.py")}
    data = {f"bbw_sim.defaults.{sub}" for sub in DEFAULT_FILES}
    assert set(tool["packages"]) == code | data
    assert {k: v for k, v in tool["package-dir"].items()} == {f"bbw_sim.defaults.{s}": s for s in DEFAULT_FILES}
    assert {k: v for k, v in tool["package-data"].items() if k in data} == {
        f"bbw_sim.defaults.{s}": [pat] for s, pat in DEFAULT_FILES.items()
    }
