"""Where config files come from: the packaged defaults, or a lab folder made by ``bbw-sim init``.

The defaults live once, at the top of the repository (``config/``, ``scenarios/``,
``hw/pedal_rig.dbc``).  setuptools maps them into the wheel as ``bbw_sim/defaults/``
(``pyproject.toml`` ``[tool.setuptools.package-dir]``), where they are found with
:mod:`importlib.resources`, so a non-editable ``pip install bbw-sim`` runs from any
folder; a source checkout (or an editable install of it) reads the repository's own
files.  A lab folder has the same layout, so the relative paths inside the files (a
rig config's ``dbc: ../hw/pedal_rig.dbc``) work in all three::

    config/      vehicle.yaml brake.yaml pedal.yaml models.yaml driver.yaml plant.yaml
                 controller.yaml timing.yaml display.yaml rig.yaml rig-ci.yaml rig-ci-vcan.yaml
    scenarios/   paper.yaml
    hw/          pedal_rig.dbc
"""

from __future__ import annotations

import importlib.resources
import shutil
from pathlib import Path

from ..errors import UserError

#: The physics and controller files every run reads, by the name of their schema.
CONFIG_FILES = ("vehicle", "brake", "pedal", "models", "driver", "plant", "controller", "timing")
#: The folders of a config tree (packaged defaults or a lab folder).
CONFIG_SUBDIR = "config"
SCENARIO_SUBDIR = "scenarios"
HW_SUBDIR = "hw"
DEFAULT_SCENARIO = "paper.yaml"
DBC_FILE = "pedal_rig.dbc"
#: Short names for the packaged rig configs (``--rig ci``); any other value is a path.
RIG_NAMES = {"lab": "rig.yaml", "ci": "rig-ci.yaml", "ci-vcan": "rig-ci-vcan.yaml"}
#: The default files, by folder (the same patterns as pyproject.toml's package-data for bbw_sim.defaults.*).
DEFAULT_FILES = {CONFIG_SUBDIR: "*.yaml", SCENARIO_SUBDIR: "*.yaml", HW_SUBDIR: "*.dbc"}


def defaults_root() -> Path:
    """The folder holding the defaults' ``config/``, ``scenarios/`` and ``hw/``.

    In an installed wheel that is ``bbw_sim/defaults``; in a source checkout it is the
    repository's top level, one folder above the package.
    """
    package = importlib.resources.files("bbw_sim")
    if not isinstance(package, Path):
        raise UserError(f"bbw-sim must be installed as files, not inside an archive ({package})")
    for root in (package / "defaults", package.parent):
        if (root / CONFIG_SUBDIR / "vehicle.yaml").is_file():
            return root
    raise UserError(
        f"the packaged defaults are missing (no {package / 'defaults'}); reinstall bbw-sim (pip install bbw-sim)"
    )


def default_path(*parts: str) -> Path:
    """A packaged default file, e.g. ``default_path("config", "vehicle.yaml")``."""
    return defaults_root().joinpath(*parts)


def config_dir_or_default(config_dir: str | Path | None) -> Path:
    return Path(config_dir) if config_dir is not None else default_path(CONFIG_SUBDIR)


def resolve_rig_path(text: str | Path) -> Path:
    """``--rig`` value: a path to a rig YAML, or one of the packaged names (lab, ci, ci-vcan)."""
    s = str(text)
    if s in RIG_NAMES:
        return default_path(CONFIG_SUBDIR, RIG_NAMES[s])
    return Path(s)


def resolve_relative(path_text: str, base_file: str | Path) -> Path:
    """A path from inside a config file: absolute, or relative to that file's folder."""
    p = Path(path_text).expanduser()
    return p if p.is_absolute() else (Path(base_file).resolve().parent / p).resolve()


def init_lab_folder(folder: str | Path) -> list[Path]:
    """Copy the packaged configs, scenarios and DBC into ``folder`` (a new or empty folder).

    Returns the files written.  Never overwrites: a folder that already holds
    any of them is refused with one line.
    """
    dest = Path(folder)
    src = defaults_root()
    if dest.exists() and not dest.is_dir():
        raise UserError(f"{dest} exists and is not a folder")
    sources = sorted(p for sub, pattern in DEFAULT_FILES.items() for p in (src / sub).glob(pattern) if p.is_file())
    clash = [dest / p.relative_to(src) for p in sources if (dest / p.relative_to(src)).exists()]
    if clash:
        raise UserError(f"{clash[0]} already exists; bbw-sim init never overwrites: choose a new folder")
    written = []
    try:
        for p in sources:
            target = dest / p.relative_to(src)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(p, target)
            written.append(target)
    except OSError as exc:
        raise UserError(f"cannot write the lab folder {dest}: {exc.strerror}") from None
    return written
