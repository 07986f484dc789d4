"""Shared helpers for reading the files a person writes (YAML) with one-line errors.

Files use millimetres and degrees with the unit in the key; conversion to SI
happens once, in the loaders that call these helpers.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from calib.errors import ConfigError, DataError

#: Suffixes that name a unit in a key, and what they mean (for messages).
UNIT_SUFFIXES = {
    "mm": "millimetres",
    "deg": "degrees",
    "m": "metres",
    "cm": "centimetres",
    "um": "micrometres",
    "in": "inches",
    "inch": "inches",
    "rad": "radians",
    "mrad": "milliradians",
    "urad": "microradians",
    "ppm": "parts per million",
    "deg_s": "degrees per second",
    "deg_s2": "degrees per second squared",
    "rad_s": "radians per second",
    "rad_s2": "radians per second squared",
    "mm_s": "millimetres per second",
    "m_s": "metres per second",
    "ms": "milliseconds",
    "s": "seconds",
}


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def load_yaml_mapping(path: str | Path, what: str) -> dict[str, Any]:
    """Read a YAML file that must hold a mapping; errors name the file."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError as err:
        raise DataError(f"{path}: no such {what} file") from err
    except OSError as err:
        raise DataError(f"{path}: cannot read {what} file: {err.strerror}") from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise DataError(f"{path}{where}: not valid YAML ({getattr(err, 'problem', err)})") from err
    if not isinstance(data, dict):
        raise ConfigError(
            f"{path}: expected a {what} (a YAML mapping of keys), got {type(data).__name__}"
        )
    return data


def _unit_of(key: str) -> tuple[str, str] | None:
    for suffix in sorted(UNIT_SUFFIXES, key=len, reverse=True):
        if key.endswith("_" + suffix) and len(key) > len(suffix) + 1:
            return key[: -len(suffix) - 1], suffix
    return None


def unit_hint(key: str, allowed: Sequence[str]) -> str | None:
    """If ``key`` is an allowed key written with another unit, say which key is wanted."""
    split = _unit_of(key)
    if split is None:
        candidates = [a for a in allowed if (_unit_of(a) or ("", ""))[0] == key]
        if candidates:
            want = candidates[0]
            unit = UNIT_SUFFIXES[(_unit_of(want) or ("", "mm"))[1]]
            return f"key '{key}' has no unit: expected '{want}' ({unit})"
        return None
    stem, suffix = split
    for a in allowed:
        a_split = _unit_of(a)
        if a_split is not None and a_split[0] == stem and a_split[1] != suffix:
            return (
                f"key '{key}' is in {UNIT_SUFFIXES[suffix]}: expected '{a}' "
                f"({UNIT_SUFFIXES[a_split[1]]})"
            )
    return None


def pydantic_message(err: ValidationError, model: type[BaseModel]) -> str:
    """The first validation error as one line: where (key path) and what."""
    errors = err.errors()
    # a key in the wrong unit shows up as 'extra' + 'missing': report the unit slip
    first = next((e for e in errors if e.get("type") == "extra_forbidden"), errors[0])
    loc = list(first.get("loc", ()))
    where = ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in loc)
    where = where.replace(".[", "[")
    if first.get("type") == "extra_forbidden" and loc:
        key = str(loc[-1])
        allowed = _allowed_keys(model, loc[:-1])
        hint = unit_hint(key, allowed)
        if hint:
            return f"{where}: {hint}"
        return f"{where}: unknown key '{key}' (expected one of: {', '.join(sorted(allowed))})"
    if first.get("type") == "missing":
        return f"{where}: required key is missing"
    got = first.get("input")
    got_s = "" if isinstance(got, Mapping) else f" (got {got!r})"
    return f"{where}: {first.get('msg')}{got_s}"


def _allowed_keys(model: type[BaseModel], loc: list[Any]) -> list[str]:
    """Field names at a location inside nested pydantic models (best effort)."""
    current: Any = model
    for part in loc:
        if isinstance(part, int):
            continue
        field = current.model_fields.get(part) if hasattr(current, "model_fields") else None
        if field is None:
            return []
        current = _inner_model(field.annotation)
        if current is None:
            return []
    return list(current.model_fields) if hasattr(current, "model_fields") else []


def _inner_model(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        found = _inner_model(arg)
        if found is not None:
            return found
    return None


def validate(model: type[BaseModel], data: Mapping[str, Any], path: str | Path) -> Any:
    """Validate ``data`` against ``model``; a failure is one ConfigError line naming the file."""
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(f"{path}: {pydantic_message(err, model)}") from err


def finite(value: float, where: str) -> float:
    """Check a number is finite, else a DataError naming ``where``."""
    if not math.isfinite(value):
        raise DataError(f"{where}: expected a finite number, got {value!r}")
    return value
