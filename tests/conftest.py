import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


@pytest.fixture(scope="session")
def cfg():
    from bbw_sim.trial import load_config

    return load_config()


# Where the packaged defaults live (bbw_sim/defaults): config files, scenarios, the rig DBC.
from bbw_sim.config import default_path  # noqa: E402

CONFIG_DIR = default_path("config")
DBC_PATH = default_path("hw", "pedal_rig.dbc")
REPO_ROOT = REPO
