"""The one JSON (and TOML) reader.

Every input file a user can hand chocaff -- annotations, camera files, grasp and
object tables, background JSON, manifests, dataset cards, overrides, label
mappings -- is read here, so a missing, unreadable or malformed file always ends
in the same kind of one-line `ChocaffError` naming the file and the problem
(never a traceback), and a document of the wrong shape is caught at the door.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any, Iterator

from chocaff.core.errors import ChocaffError


def _text(path: Path, what: str) -> str:
    if path.is_dir():
        raise ChocaffError(f"{what} is a directory, expected a file", path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ChocaffError(f"{what} not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ChocaffError(f"cannot read {what} ({exc.__class__.__name__}: {exc})", path) from None


def _check_shape(data: Any, expect: "type | None", path: Path, what: str) -> Any:
    if expect is not None and not isinstance(data, expect):
        kinds: dict[type, str] = {dict: "an object", list: "a list"}
        kind = kinds.get(expect, expect.__name__)
        raise ChocaffError(f"{what} must be {kind}, got {type(data).__name__}", path)
    return data


def parse_json(text: str, path: "str | Path", what: str = "JSON file", expect: "type | None" = None) -> Any:
    """Parse `text` (read from `path`, which only names errors)."""
    path = Path(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ChocaffError(f"malformed {what} ({exc.msg} at line {exc.lineno})", path) from None
    except RecursionError:
        raise ChocaffError(f"malformed {what} (nested too deeply)", path) from None
    return _check_shape(data, expect, path, what)


def read_json(path: "str | Path", what: str = "JSON file", expect: "type | None" = None) -> Any:
    """The parsed document at `path`; `expect` (dict or list) checks its top-level type."""
    path = Path(path)
    return parse_json(_text(path, what), path, what, expect)


def read_toml_or_json(path: "str | Path", what: str = "file", expect: "type | None" = dict) -> Any:
    """A .json file as JSON, anything else as TOML (overrides, label mappings, protocols)."""
    path = Path(path)
    text = _text(path, what)
    if path.suffix.lower() == ".json":
        return parse_json(text, path, what, expect)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ChocaffError(f"malformed {what} ({' '.join(str(exc).split())})", path) from None
    return _check_shape(data, expect, path, what)


def iter_jsonl(path: "str | Path", what: str = "JSON-lines file") -> Iterator[tuple[int, Any]]:
    """(line number, parsed row) for every non-blank line; a bad line names its number."""
    path = Path(path)
    for n, line in enumerate(_text(path, what).splitlines(), 1):
        if not line.strip():
            continue
        try:
            yield n, json.loads(line)
        except (json.JSONDecodeError, RecursionError) as exc:
            raise ChocaffError(f"line {n}: malformed {what} row ({exc})", path) from None


# ---- strict field types ---------------------------------------------------------------------------
# JSON's `true` is not the number 1, "01" is not two numbers and 12.7 is not an integer: Python's float()
# and int() accept all three, so every field read from a user's file goes through these instead. Each
# names the file and the field in one line ("<file>: <what> 'key': expected ..., found ...").


def field_error(path: "str | Path | None", key: str, problem: str, what: str = "field") -> ChocaffError:
    return ChocaffError(f"{what} {key!r}: {problem}", path)


def as_number(value: Any, path: "str | Path | None", key: str, what: str = "field") -> float:
    """A finite JSON number (not a boolean, not a string)."""
    import math

    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise field_error(path, key, f"expected a finite number, found {value!r:.60}", what)
    return float(value)


def as_integer(value: Any, path: "str | Path | None", key: str, what: str = "field", *, minimum: int = 0) -> int:
    """A JSON integer (2.0 accepted as 2; not 2.5, not true, not "2"), at least `minimum`."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise field_error(path, key, f"expected an integer, found {value!r:.60}", what)
    if value < minimum:
        raise field_error(path, key, f"must be at least {minimum}, found {value}", what)
    return value


def as_numbers(value: Any, n: int, path: "str | Path | None", key: str, what: str = "field") -> tuple[float, ...]:
    """A JSON list of exactly `n` finite numbers."""
    if not isinstance(value, list) or len(value) != n:
        raise field_error(path, key, f"expected a list of {n} numbers, found {value!r:.60}", what)
    return tuple(as_number(v, path, key, what) for v in value)


def as_bool(value: Any, path: "str | Path | None", key: str, what: str = "field") -> bool:
    if not isinstance(value, bool):
        raise field_error(path, key, f"expected true or false, found {value!r:.60}", what)
    return value


def as_str(value: Any, path: "str | Path | None", key: str, what: str = "field") -> str:
    if not isinstance(value, str):
        raise field_error(path, key, f"expected a string, found {value!r:.60}", what)
    return value


def dataclass_fields(cls: type, doc: Any, path: "str | Path | None", what: str = "field") -> dict[str, Any]:
    """The keys of `doc` that are fields of dataclass `cls`, each checked against the field's declared type
    (int, float, str, bool, or one of those `| None`); other field types pass unchecked. For records
    rebuilt from files people pass around (a run's config inside its checkpoint)."""
    import dataclasses

    if not isinstance(doc, dict):
        raise ChocaffError(f"{what}s must be an object, got {type(doc).__name__}", path)
    checks = {"int": lambda v, k: as_integer(v, path, k, what, minimum=-(1 << 63)),
              "float": lambda v, k: as_number(v, path, k, what), "bool": lambda v, k: as_bool(v, path, k, what),
              "str": lambda v, k: as_str(v, path, k, what)}
    out = {}
    for f in dataclasses.fields(cls):
        if f.name not in doc:
            continue
        kind = str(f.type).replace(" ", "")
        optional = kind.endswith("|None")
        value = doc[f.name]
        check = checks.get(kind.removesuffix("|None"))
        out[f.name] = value if check is None or (optional and value is None) else check(value, f.name)
    return out
