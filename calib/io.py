"""Shared helpers for reading the files a person writes (YAML) with one-line errors,
and the one conversion of values to strict JSON (:func:`json_safe`: report.json, the
JSON export, validation.json).

Files use millimetres and degrees with the unit in the key; conversion to SI
happens once, in the loaders that call these helpers.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import math
import re
import unicodedata
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import UnionType
from typing import Annotated, Any, Union, get_args, get_origin

import numpy as np
import yaml
from pydantic import AfterValidator, BaseModel, ValidationError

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


def json_safe(value: Any) -> Any:
    """``value`` as plain JSON values, for strict JSON (RFC 8259): mappings (keys as
    text), lists and tuples as lists, numpy arrays and scalars as Python ones, dates and
    times as ISO text, every non-finite float (NaN, infinities) as None, None, booleans,
    integers and text as they are, anything else (a path) as its text."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        return json_safe(value.item())
    if isinstance(value, _dt.date | _dt.time):
        return value.isoformat()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, bool | int | str):
        return value
    return str(value)


def read_text(path: str | Path, what: str) -> str:
    """The text of a file a person wrote: UTF-8, with or without a BOM (what spreadsheets
    and some editors write). Every failure is one DataError naming the file: missing, a
    directory, unreadable, or not UTF-8 (with the byte offset and line of the first bad
    byte)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError as err:
        raise DataError(f"{path}: no such {what} file") from err
    except IsADirectoryError as err:
        raise DataError(f"{path}: is a directory, expected a {what} file") from err
    except OSError as err:
        raise DataError(f"{path}: cannot read {what} file: {err.strerror}") from err
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = raw.count(b"\n", 0, err.start) + 1
        raise DataError(
            f"{path} line {line}: not UTF-8 text (byte {err.start}: 0x{raw[err.start]:02x}); "
            f"save the {what} file as UTF-8"
        ) from err


class DuplicateKeyError(yaml.constructor.ConstructorError):
    """A YAML mapping that holds the same key twice."""


class StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping (the plain loader
    silently keeps the last one; merge keys ``<<`` may still be overridden), and reads
    numbers as YAML 1.2's core schema does, plain decimal only.

    ``1e-3`` and ``2.0e7`` are numbers (YAML 1.1 wants ``1.0e-3`` and reads the others
    as text). The YAML 1.1 forms that YAML 1.2 readers take differently are NOT numbers
    here: they stay text, which :func:`validate` refuses where a number belongs, naming
    the form (:func:`number_form_hint`). A file must not mean one length to this loader
    and another to the next tool: ``1:30`` is 90 (base 60) in YAML 1.1 and text in 1.2;
    ``017`` is 15 (octal) in 1.1 and 17 in 1.2; ``0x10``, ``0o17``, ``0b1`` and ``1_000``
    are a slip more often than an intent in a length or an angle."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                try:
                    first = seen.get(key)
                except TypeError:  # unhashable key: the base class reports it
                    continue
                if first is not None:
                    raise DuplicateKeyError(
                        None, None, f"duplicate key '{key}' (first given on line {first})",
                        key_node.start_mark)
                seen[key] = line
        return super().construct_mapping(node, deep=deep)


_INT_TAG, _FLOAT_TAG = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"
# the base resolvers minus YAML 1.1's ints and floats (base 60, octal, hex, binary, '_')
StrictLoader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag not in (_INT_TAG, _FLOAT_TAG)]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
# YAML 1.2 core floats (a '.' or an exponent; resolvers run in order, so a float must
# not match a plain int) and decimal ints without a leading zero
StrictLoader.add_implicit_resolver(
    _FLOAT_TAG,
    re.compile(r"""^(?:[-+]?(?:[0-9]+\.[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?
                   |[-+]?[0-9]+[eE][-+]?[0-9]+
                   |[-+]?\.(?:inf|Inf|INF)
                   |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)
StrictLoader.add_implicit_resolver(
    _INT_TAG, re.compile(r"^[-+]?(?:0|[1-9][0-9]*)$"), list("-+0123456789"))

#: YAML 1.1 number forms the strict loader leaves as text, and why (for messages)
_NUMBER_FORMS: tuple[tuple[re.Pattern[str], str], ...] = (
    (re.compile(r"^[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?$"),
     "YAML 1.1 reads it in base 60 (1:30 = 90), YAML 1.2 as text"),
    (re.compile(r"^[-+]?0[xXoObB][0-9a-fA-F_]*$"),
     "hexadecimal, octal and binary are not read as numbers here"),
    (re.compile(r"^[-+]?0[0-9_]+$"),
     "YAML 1.1 reads a leading 0 as octal (017 = 15), YAML 1.2 as decimal"),
    (re.compile(r"^[-+]?[0-9.]*[0-9]_[0-9_.eE+-]*$"),
     "digit separators '_' are not read here (write 1000, not 1_000)"),
)


def number_form_hint(text: str) -> str | None:
    """Why ``text`` (a YAML scalar left as text) is not read as a number, if it is one of
    YAML 1.1's number forms (base 60, octal, hex, binary, '_' separators); else None."""
    for pattern, why in _NUMBER_FORMS:
        if pattern.match(text.strip()):
            return why
    return None


def within(lo: float, hi: float, unit: str, reason: str, *, open_lo: bool = False
           ) -> AfterValidator:
    """A pydantic validator for a number's physical bounds, for ``Annotated[float, ...]``:
    ``lo <= v <= hi`` (``lo < v`` with ``open_lo``), else the message says the bound,
    its unit and ``reason`` (why no real value lies beyond)."""
    if lo == -hi and not open_lo:
        bound = f"|value| <= {hi:g} {unit}"
    else:
        bound = f"a value in {'(' if open_lo else '['}{lo:g}, {hi:g}] {unit}"

    def check(v: float) -> float:
        if not ((lo < v) if open_lo else (lo <= v)) or not v <= hi:
            raise ValueError(f"expected {bound} ({reason})")
        return v

    return AfterValidator(check)


#: A location inside a YAML document: mapping keys (str) and list indices (int).
Loc = tuple[str | int, ...]


class YamlMapping(dict[str, Any]):
    """A YAML mapping as a plain dict, plus where it came from.

    Attributes:
        source: the file (for messages).
        lines: 1-based line of every value, by location (``("joints", 0, "d_mm")``).
    """

    source: Path
    lines: dict[Loc, int]

    def where(self, loc: Sequence[Any] = ()) -> str:
        """``<file> line <n>`` of ``loc`` for a message (just the file if unknown)."""
        line = self.line_of(loc)
        return f"{self.source}" if line is None else f"{self.source} line {line}"

    def line_of(self, loc: Sequence[Any]) -> int | None:
        """Line of the deepest known part of ``loc`` (a pydantic error location)."""
        best: int | None = self.lines.get(())
        prefix: list[str | int] = []
        for part in loc:
            if not isinstance(part, (str, int)):
                break
            prefix.append(part)
            found = self.lines.get(tuple(prefix))
            if found is None:
                # pydantic's extra parts (e.g. 'function-after[...]', union tags): skip them
                prefix.pop()
                continue
            best = found
        return best


def _node_lines(node: yaml.Node, loc: Loc, out: dict[Loc, int], depth: int = 0) -> None:
    out.setdefault(loc, node.start_mark.line + 1)
    if depth > 100:
        return
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            if isinstance(key_node, yaml.ScalarNode):
                _node_lines(value_node, (*loc, str(key_node.value)), out, depth + 1)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _node_lines(item, (*loc, i), out, depth + 1)


def parse_yaml(text: str, name: str | Path) -> tuple[Any, dict[Loc, int]]:
    """Parse YAML text with :class:`StrictLoader`; return the data and the line of every
    value. A syntax error or a duplicate key is one DataError naming ``name`` and line."""
    text = text.removeprefix("\ufeff")
    try:
        # the reader checks every character as the loader is built: inside the try
        loader = StrictLoader(text)
    except yaml.reader.ReaderError as err:
        raise DataError(f"{name} line {text.count(chr(10), 0, err.position) + 1}: not "
                        f"valid YAML ({_unacceptable(err.character)})") from err
    try:
        node = loader.get_single_node()
        lines: dict[Loc, int] = {}
        if node is not None:
            _node_lines(node, (), lines)
        data = loader.construct_document(node) if node is not None else None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or err
        if isinstance(err, DuplicateKeyError):
            raise DataError(f"{name}{where}: {problem}") from err
        raise DataError(f"{name}{where}: not valid YAML ({problem})") from err
    finally:
        loader.dispose()
    return data, lines


def _unacceptable(character: str | int) -> str:
    """A character YAML does not allow in a file, for a message: ``control character
    0x00`` (C0, DEL, C1), else its code point (``character U+FFFE``: a surrogate or a
    non-character)."""
    code = character if isinstance(character, int) else ord(character)
    if unicodedata.category(chr(code)) == "Cc":
        return f"control character 0x{code:02x}"
    return f"character U+{code:04X}"


def load_yaml_mapping(path: str | Path, what: str, text: str | None = None) -> YamlMapping:
    """Read a YAML file that must hold a mapping; errors name the file (and line).

    UTF-8 with or without a BOM; duplicate keys are refused. The result remembers the
    line of every value, so :func:`validate` can name it. With ``text``, that text is
    parsed and ``path`` only names it in messages (e.g. a config stored in a session)."""
    path = Path(path)
    if text is None:
        text = read_text(path, what)
    data, lines = parse_yaml(text, path)
    if not isinstance(data, dict):
        raise ConfigError(
            f"{path}: expected a {what} (a YAML mapping of keys), got {type(data).__name__}"
        )
    out = YamlMapping(data)
    out.source = path
    out.lines = lines
    return out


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


def _reported_error(err: ValidationError) -> Any:
    errors = err.errors()
    # a key in the wrong unit shows up as 'extra' + 'missing': report the unit slip
    return next((e for e in errors if e.get("type") == "extra_forbidden"), errors[0])


def error_loc(err: ValidationError) -> tuple[Any, ...]:
    """The location (keys, indices) of the error :func:`pydantic_message` reports."""
    return tuple(_reported_error(err).get("loc", ()))


def pydantic_message(err: ValidationError, model: type[BaseModel]) -> str:
    """The first validation error as one line: where (key path) and what."""
    first = _reported_error(err)
    loc = list(first.get("loc", ()))
    where = _where(loc)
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
    msg = str(first.get("msg")).removeprefix("Value error, ")
    return f"{where}: {msg}{got_s}"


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


def _where(loc: Sequence[Any]) -> str:
    return ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in loc).replace(".[", "[")


def _is_number_type(annotation: Any) -> bool:
    return annotation in (float, int)


def _non_number(annotation: Any, value: Any, loc: Loc) -> tuple[Loc, Any] | None:
    """The first place where ``value`` holds a YAML boolean, a string or a non-finite
    number where ``annotation`` wants a number (pydantic's lax mode would take ``yes`` as
    1, ``"2"`` as 2 and ``.nan`` as NaN)."""
    origin, args = get_origin(annotation), get_args(annotation)
    if origin is Annotated:
        return _non_number(args[0], value, loc)
    if _is_number_type(annotation):
        if isinstance(value, bool) or isinstance(value, str):
            return loc, value
        if isinstance(value, float) and not math.isfinite(value):
            return loc, value
        return None
    if origin in (Union, UnionType):
        if value is None:
            return None
        # refused only if every option refuses it (bool | float takes a boolean)
        refusals = [_non_number(a, value, loc) for a in args if a is not type(None)]
        return None if any(r is None for r in refusals) else refusals[0]
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        if not isinstance(value, Mapping):
            return None
        for name, fld in annotation.model_fields.items():
            key = fld.alias or name
            if key in value:
                found = _non_number(fld.annotation, value[key], (*loc, key))
                if found is not None:
                    return found
        return None
    if origin in (list, tuple, Sequence, set, frozenset) and isinstance(value, list):
        for i, item in enumerate(value):
            if origin is tuple and args and args[-1] is not Ellipsis:
                if i >= len(args):
                    return None
                item_type = args[i]
            else:
                item_type = args[0] if args else Any
            found = _non_number(item_type, item, (*loc, i))
            if found is not None:
                return found
        return None
    if origin in (dict, Mapping) and len(args) == 2 and isinstance(value, Mapping):
        for k, item in value.items():
            found = _non_number(args[1], item, (*loc, str(k)))
            if found is not None:
                return found
    return None


#: the key that names an entry of a list in a config file, by the list's own key (a
#: program's touch by its face, a gauge face by its id), so that an error inside the
#: entry says which one it is. Per list: a key another schema names its entries by is,
#: here, only a key the error may be about (a gauge face's stray ``face: top``)
ENTRY_KEYS = {"touches": "face", "faces": "id"}
#: the longest entry name an error shows whole (a longer one is cut, with '...')
ENTRY_NAME_MAX = 40


def _line_text(data: Mapping[str, Any], loc: Sequence[Any]) -> str:
    line = data.line_of(loc) if isinstance(data, YamlMapping) else None
    return ("" if line is None else f" line {line}") + _entry_text(data, loc)


def _entry_text(data: Mapping[str, Any], loc: Sequence[Any]) -> str:
    """' (face plate_hi)' for an error inside a list entry that names itself (the
    innermost such entry on the path ``loc``), else ''."""
    label, node, parent = "", data, None
    for part in loc:
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            break
        key = ENTRY_KEYS.get(parent) if isinstance(parent, str) else None
        if (key is not None and isinstance(part, int) and isinstance(node, Mapping)
                and isinstance(node.get(key), str)):
            label = f" ({key} {_entry_name(node[key])})"
        parent = part
    return label


def _entry_name(name: str) -> str:
    """An entry's name for a one-line message: as written, escaped (``'pl\\nate'``) when
    it holds a line break or another invisible character, cut after
    :data:`ENTRY_NAME_MAX` characters."""
    cut = name[:ENTRY_NAME_MAX] + ("..." if len(name) > ENTRY_NAME_MAX else "")
    return cut if name.isprintable() else repr(cut)


def validate(model: type[BaseModel], data: Mapping[str, Any], path: str | Path) -> Any:
    """Validate ``data`` against ``model``; a failure is one ConfigError line naming the file
    and, for data from :func:`load_yaml_mapping`, the line.

    Where the model wants a number, a YAML boolean (``yes``, ``true``, ``on``), a string or
    a non-finite number (``.nan``, ``.inf``) is refused (pydantic alone would take them)."""
    bad = _non_number(model, data, ())
    if bad is not None:
        loc, value = bad
        if isinstance(value, bool):
            got = f"{value!r} (YAML reads yes/no/on/off/true/false as booleans)"
        elif isinstance(value, str):
            hint = number_form_hint(value)
            got = f"the text {value!r}" + (f": {hint}; write a plain decimal number"
                                           if hint else "")
        else:
            got = repr(value)
        raise ConfigError(f"{path}{_line_text(data, loc)}: {_where(loc)}: expected a finite "
                          f"number, got {got}")
    try:
        return model.model_validate(data)
    except ValidationError as err:
        err_loc = list(_reported_error(err).get("loc", ()))
        raise ConfigError(f"{path}{_line_text(data, err_loc)}: {pydantic_message(err, model)}") \
            from err


def finite(value: float, where: str) -> float:
    """Check a number is finite, else a DataError naming ``where``."""
    if not math.isfinite(value):
        raise DataError(f"{where}: expected a finite number, got {value!r}")
    return value


#: the repository root: the second place a config's relative path is looked for
REPO_ROOT = Path(__file__).resolve().parents[1]


def config_path(base: Path, text: str | Path, where: str | None = None) -> Path:
    """A file named in a config file (a rig's ``twin: {robot, gauge, profile}``,
    ``robot.eds``): an absolute path as written; a relative one against the config
    file's folder ``base`` first (a user's rig beside its own files), then against the
    repository root (:data:`REPO_ROOT`: the shipped rigs name ``configs/robots/...``).
    Never against the caller's directory, so a config names the same files from any
    working directory. A ConfigError starting with ``where`` (default ``base``) and
    naming every place tried when none exists."""
    p = Path(text)
    tried = [p] if p.is_absolute() else list(dict.fromkeys(
        (Path(base).absolute() / p, REPO_ROOT / p)))
    for cand in tried:
        if cand.exists():
            return cand
    raise ConfigError(f"{where or base}: no such file {str(text)!r} (a relative path is "
                      "looked for beside the config file, then in the repository; tried "
                      f"{', '.join(str(c) for c in tried)})")
