"""Reading and validating one YAML file: every failure is one :class:`ConfigError` line naming
the file, the key, the value and what is allowed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from ..errors import ConfigError


# --------------------------------------------------------------------------- loading
def _allowed_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str] | None:
    """Walk ``model`` along ``loc`` (minus its last item) and list the keys allowed there."""
    cls: Any = model
    for part in loc[:-1]:
        if isinstance(cls, type) and issubclass(cls, BaseModel):
            field = cls.model_fields.get(str(part))
            if field is None:
                return None
            cls = field.annotation
        else:
            # dict[str, X] or a union: take the model inside, if any
            args = getattr(cls, "__args__", ())
            models = [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]
            if not models:
                inner = [getattr(a, "__args__", ()) for a in args]
                models = [b for grp in inner for b in grp if isinstance(b, type) and issubclass(b, BaseModel)]
            if len(models) != 1:
                return None
            cls = models[0]
            if str(part) in cls.model_fields:
                cls = cls.model_fields[str(part)].annotation
    if isinstance(cls, type) and issubclass(cls, BaseModel):
        return sorted(cls.model_fields)
    return None


def _describe(model: type[BaseModel], err: dict[str, Any]) -> tuple[str, object, str]:
    loc = tuple(err.get("loc", ()))
    key = ".".join(str(p) for p in loc) or "<top level>"
    value = err.get("input")
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        allowed = _allowed_keys(model, loc)
        what = "unknown key" + (f"; allowed here: {', '.join(allowed)}" if allowed else "")
    elif kind == "missing":
        what = "required key is missing"
        value = None
    else:
        what = err.get("msg", "invalid value")
        what = what.removeprefix("Value error, ")
    return key, value, what


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file; any failure is a one-line :class:`ConfigError`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(p, "<file>", str(p), "file not found") from None
    except OSError as exc:
        raise ConfigError(p, "<file>", str(p), f"cannot be read ({exc.strerror})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "somewhere"
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(p, "<yaml>", where, f"not valid YAML: {problem}") from None


def validate(model: type[BaseModel], data: Any, path: str | Path) -> Any:
    """Validate ``data`` (already parsed) against ``model``, raising one ConfigError line."""
    if not isinstance(data, dict):
        raise ConfigError(path, "<top level>", data, "the file must hold a mapping of keys")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        key, value, what = _describe(model, exc.errors()[0])
        raise ConfigError(path, key, value, what) from None


def load(model: type[BaseModel], path: str | Path) -> Any:
    """Read and validate one YAML file."""
    return validate(model, read_yaml(path), path)

