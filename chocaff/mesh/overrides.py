"""User corrections to automatic labels, from a TOML or JSON file (no code needed).

A file is a list of rules applied in order after automatic labelling; a later
rule wins over an earlier one. Each rule names one selection and a label:

    # overrides.toml
    [[override]]
    faces = "0-99, 120, 200-210"     # face indices (inclusive ranges), as in the output USD
    label = "contain"

    [[override]]
    box = { min = [-0.05, -0.05, 0.09], max = [0.05, 0.05, 0.12] }   # metres, output frame
    label = "graspable"

    [[override]]
    plane = { point = [0, 0, 0.095], normal = [0, 0, 1] }   # faces on the normal's side
    label = "graspable"
    only = "contain"                  # optional: relabel only faces that currently have this label

JSON: {"override": [{"faces": "0-99", "label": "contain"}, ...]} or a bare list.
Regions select faces by centroid, in the output frame (after --up/--unit).
What was applied is recorded in the USD customData (`overrides`).
"""

from __future__ import annotations

from chocaff._compat import renamed

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from chocaff.core.classes import Affordance
from chocaff.core.errors import ChocaffError
from chocaff.core.jsonio import read_toml_or_json
from chocaff.core.images import sha256_file

_LABELS = {"graspable": int(Affordance.GRASPABLE), "contain": int(Affordance.CONTAIN)}
_KINDS = ("faces", "box", "plane")


@dataclass(frozen=True)
class Rule:
    kind: str  # "faces" | "box" | "plane"
    label: int
    only: int | None
    ranges: tuple[tuple[int, int], ...] = ()
    box_min: tuple[float, float, float] | None = None
    box_max: tuple[float, float, float] | None = None
    point: tuple[float, float, float] | None = None
    normal: tuple[float, float, float] | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"label": _name(self.label)}
        if self.only is not None:
            out["only"] = _name(self.only)
        if self.kind == "faces":
            out["faces"] = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in self.ranges)
        elif self.kind == "box":
            assert self.box_min is not None and self.box_max is not None  # parse_rules sets a box rule's corners
            out["box"] = {"min": list(self.box_min), "max": list(self.box_max)}
        else:
            assert self.point is not None and self.normal is not None  # ... and a plane rule's point and normal
            out["plane"] = {"point": list(self.point), "normal": list(self.normal)}
        return out


@dataclass(frozen=True)
class Overrides:
    rules: tuple[Rule, ...]
    source: str = ""
    sha256: str = ""


def _name(label: int) -> str:
    return next(k for k, v in _LABELS.items() if v == label)


def _label(value: Any, where: str, path: Path) -> int:
    key = str(value).strip().lower()
    if key in _LABELS:
        return _LABELS[key]
    if key in ("1", "2"):
        return int(key)
    raise ChocaffError(f"{where}: unknown label {value!r} (expected graspable or contain)", path)


def parse_ranges(text: "str | int | list", where: str, path: Path) -> tuple[tuple[int, int], ...]:
    """"0-99, 120" -> ((0, 99), (120, 120)); also a list of such items or ints."""
    items = text if isinstance(text, list) else [text]
    out = []
    for item in items:
        for part in str(item).split(","):
            part = part.strip()
            if not part:
                continue
            lo, sep, hi = part.partition("-")
            try:
                a, b = int(lo), int(hi) if sep else int(lo)
            except ValueError:
                raise ChocaffError(f"{where}: bad face range {part!r} (expected N or N-M)", path) from None
            if a < 0 or b < a:
                raise ChocaffError(f"{where}: bad face range {part!r}", path)
            out.append((a, b))
    if not out:
        raise ChocaffError(f"{where}: empty face range", path)
    return tuple(out)


def _vec(value: Any, where: str, path: Path, *, nonzero: bool = False) -> tuple[float, float, float]:
    numbers = isinstance(value, (list, tuple)) and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)  # not true, not "1"
    v = tuple(float(x) for x in value) if numbers else ()
    if len(v) != 3 or not np.isfinite(v).all() or (nonzero and not any(v)):
        raise ChocaffError(f"{where}: expected three finite numbers, got {value!r}", path)
    return v


def parse_rules(data: Any, path: Path) -> tuple[Rule, ...]:
    entries = data.get("override", data.get("overrides")) if isinstance(data, dict) else data
    if not isinstance(entries, list) or not entries:
        raise ChocaffError("no rules: expected [[override]] tables (TOML) or a list (JSON)", path)
    rules = []
    for i, e in enumerate(entries):
        where = f"rule {i + 1}"
        if not isinstance(e, dict):
            raise ChocaffError(f"{where}: expected a table", path)
        kinds = [k for k in _KINDS if k in e]
        if len(kinds) != 1:
            raise ChocaffError(f"{where}: needs exactly one of faces, box, plane", path)
        unknown = set(e) - {*_KINDS, "label", "only"}
        if unknown:
            raise ChocaffError(f"{where}: unknown keys {sorted(unknown)}", path)
        if "label" not in e:
            raise ChocaffError(f"{where}: missing label", path)
        label = _label(e["label"], where, path)
        only = _label(e["only"], where, path) if "only" in e else None
        kind = kinds[0]
        if kind == "faces":
            rules.append(Rule("faces", label, only, ranges=parse_ranges(e["faces"], where, path)))
        elif kind == "box":
            b = e["box"]
            if not isinstance(b, dict) or "min" not in b or "max" not in b:
                raise ChocaffError(f"{where}: box needs min and max", path)
            lo, hi = _vec(b["min"], where, path), _vec(b["max"], where, path)
            if any(h < l for l, h in zip(lo, hi)):
                raise ChocaffError(f"{where}: box max is below min", path)
            rules.append(Rule("box", label, only, box_min=lo, box_max=hi))
        else:
            pl = e["plane"]
            if not isinstance(pl, dict) or "point" not in pl or "normal" not in pl:
                raise ChocaffError(f"{where}: plane needs point and normal", path)
            rules.append(Rule("plane", label, only, point=_vec(pl["point"], where, path),
                              normal=_vec(pl["normal"], where, path, nonzero=True)))
    return tuple(rules)


def read_overrides(path: "str | Path") -> Overrides:
    """Parse a TOML (.toml) or JSON (.json) overrides file."""
    path = Path(path)
    data = read_toml_or_json(path, "overrides file", expect=None)
    return Overrides(parse_rules(data, path), source=path.name, sha256=sha256_file(path))


def select(rule: Rule, mesh: trimesh.Trimesh, path: "Path | None" = None) -> np.ndarray:
    """Boolean mask of the faces a rule's selection covers (before `only`)."""
    n = len(mesh.faces)
    mask = np.zeros(n, dtype=bool)
    if rule.kind == "faces":
        for a, b in rule.ranges:
            if b >= n:
                raise ChocaffError(f"face range {a}-{b} is outside the mesh ({n} faces, 0-{n - 1})", path)
            mask[a : b + 1] = True
        return mask
    c = mesh.triangles_center
    if rule.kind == "box":
        return np.all((c >= np.asarray(rule.box_min)) & (c <= np.asarray(rule.box_max)), axis=1)
    normal = np.asarray(rule.normal, dtype=np.float64)
    normal = normal / np.linalg.norm(normal)
    return (c - np.asarray(rule.point)) @ normal >= 0


def apply_overrides(
    labels: np.ndarray, mesh: trimesh.Trimesh, overrides: Overrides, path: "Path | None" = None
) -> tuple[np.ndarray, dict[str, Any]]:
    """New labels with the rules applied in order, and the record for customData."""
    out = np.asarray(labels, dtype=np.uint8).copy()
    applied = []
    for rule in overrides.rules:
        mask = select(rule, mesh, path)
        if rule.only is not None:
            mask &= out == rule.only
        changed = int((out[mask] != rule.label).sum())
        out[mask] = rule.label
        applied.append({**rule.to_json(), "faces_selected": int(mask.sum()), "faces_changed": changed})
    record = {
        "file": overrides.source,
        "sha256": overrides.sha256,
        "rules": applied,
        "faces_changed": int((out != np.asarray(labels)).sum()),
    }
    return out, record


__getattr__ = renamed(__name__, {"load_overrides": "read_overrides"})  # 0.1's verbs, for one release
