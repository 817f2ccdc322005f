"""config/display.yaml validates; bad values are one ConfigError line naming file, key and rule."""

from __future__ import annotations

import pytest
import yaml

from bbw_sim.config.display import DEFAULT_DISPLAY_CONFIG, default_frame_rate_hz, load_display_config
from bbw_sim.errors import ConfigError


def write_variant(tmp_path, edit) -> str:
    data = yaml.safe_load(DEFAULT_DISPLAY_CONFIG.read_text())
    edit(data)
    path = tmp_path / "display.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_default_config_loads() -> None:
    cfg = load_display_config()
    assert default_frame_rate_hz() == 20.0  # paper sec. 4.1, from timing.yaml: the display has no rate of its own
    assert cfg.speedometer.max_kmh > cfg.speedometer.min_kmh
    assert cfg.texts.break_


@pytest.mark.parametrize(
    ("edit", "key", "words"),
    [
        (lambda d: d["camera"].update(horizontal_fov_deg=0), "camera.horizontal_fov_deg", "greater than"),
        (lambda d: d["speedometer"].update(max_kmh=-1), "speedometer.max_kmh", "greater than"),
        (lambda d: d["speedometer"].update(min_kmh=300), "speedometer", "max_kmh"),
        (lambda d: d["window"].update(widht_px=800), "window.widht_px", "allowed here: fullscreen, height_px"),
        (lambda d: d["colours"].update(sky=[0, 0, 256]), "colours.sky.2", "less than or equal to 255"),
        (lambda d: d.update(frame_rate_hz=20.0), "frame_rate_hz", "unknown key"),
        (lambda d: d.pop("event_poll_hz"), "event_poll_hz", "missing"),
    ],
)
def test_bad_values_are_one_line_errors(tmp_path, edit, key, words) -> None:
    path = write_variant(tmp_path, edit)
    with pytest.raises(ConfigError) as err:
        load_display_config(path)
    msg = str(err.value)
    assert "\n" not in msg and path in msg and f"'{key}'" in msg and words in msg, msg
