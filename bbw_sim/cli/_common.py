"""What several verbs' ``run`` do before their work: refuse an output that exists, read the pedal feels."""

from __future__ import annotations

from pathlib import Path

from bbw_sim.errors import UserError


def refuse_existing(path: Path | None, option: str) -> None:
    """Writers never overwrite: refuse ``path`` up front (before any work) when it exists."""
    if path is not None and (path.exists() or path.is_symlink()):
        raise UserError(f"{path} already exists and is never overwritten: choose another {option}")


def pedal_feels(config_dir: Path | None) -> tuple[object, Path, object]:
    """``fit`` and ``surface``: the pedal.yaml in use (validated), its path, and ``check(where, data=None)``,
    which validates ``data`` (None: the YAML file ``where``) as that pedal.yaml's ``feels:`` mapping
    through its schema and returns the feels, or raises a ConfigError naming ``where`` (analysis/
    imports no config: the schema is handed to it)."""
    from bbw_sim.config import PedalConfig, config_dir_or_default, read_yaml, validate

    path = config_dir_or_default(config_dir) / "pedal.yaml"
    raw = read_yaml(path)
    pedal = validate(PedalConfig, raw, path)

    def check(where: Path, data: object = None) -> object:
        feels = read_yaml(where) if data is None else data
        if isinstance(feels, dict) and "feels" in feels:
            raise UserError(
                f"{where} is a whole pedal.yaml, not a FEEL file: draw one of its feels with "
                f"--config-dir {where.parent} and pedal:NAME"
            )
        return validate(PedalConfig, {**raw, "feels": feels}, where).feels

    return pedal, path, check
