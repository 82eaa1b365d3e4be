"""Split protocols: which (object, background) frames go to which split.

A protocol is a small TOML file (``manifests/*.toml``) so that the held-out sets
are declared, reviewed and versioned rather than hidden in code. Loading it
validates the hold-out rules; ``Protocol.validate`` repeats the checks on a
concrete universe (the objects and backgrounds a run actually has).

File format (see ``manifests/README.md``)::

    name = "choc_aff"
    [universe]                     # optional: lets loading check every frame
    objects = { range = [0, 48] }  # or a list of ids
    backgrounds = { count = 30 }   # 000000.png ... 000029.png, or a list
    [[split]]
    name = "validation"            # role defaults to the name when it is a CHOC split
    objects = [4, 21, 33]          # list | "all" | "rest" | {ids|categories|fraction|same_as ...}
    backgrounds = "all"            # list | "all" | "rest" | {same_as|fraction ...}
    backgrounds_per_object = 4     # optional: each object gets only 4 of the split's backgrounds
    [[drop]]                       # optional explicit drops
    objects = [7]
    backgrounds = ["000003.png"]

Selectors:
- a list: exactly these ids (objects: ints; backgrounds: file names, or ints
  meaning CHOC names ``{i:06d}.png``);
- ``"all"``: everything;
- ``"rest"``: everything no *other* split names explicitly (lists, ``ids``,
  ``categories`` and ``fraction`` selectors count as naming; ``all``, ``rest``
  and ``same_as`` do not);
- ``{same_as = "training"}``: the same set as another split's selector;
- ``{ids = [...]}``, ``{categories = ["box", ...]}``: by id or container category;
- ``{fraction = 0.125, seed = 0, offset = 0.0}``: each id independently, by a
  uniform draw u seeded with (seed, id): taken when offset <= u < offset+fraction.
  Per-id draws keep a split stable when objects are added to the library, and
  two splits with the same seed and non-overlapping [offset, offset+fraction)
  ranges are disjoint by construction. May be combined with ``categories``.

``backgrounds_per_object = K`` (optional, per split): of the backgrounds a
split gives an object, only K are rendered, the K with the lowest draw seeded
with (split, object, background). Why: with dozens of backgrounds the full
object x background product is more frames than a default run can afford, and
K backgrounds per object spread the same frame budget over every background.
Thinning never moves a frame to another split, so the hold-out rules stand.
"""

from __future__ import annotations

from chocaff._compat import renamed

import functools
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, NoReturn

import numpy as np

from chocaff.core.classes import Category
from chocaff.core.errors import ChocaffError
from chocaff.core.paths import safe_name
from chocaff.core.jsonio import read_toml_or_json

#: Roles that carry hold-out rules (CHOC-FORMAT.md section 3).
ROLES: tuple[str, ...] = ("training", "validation", "test_background", "test_instances")

_SPECIAL = ("all", "rest")


def background_name(value: "str | int") -> str:
    """CHOC background ids are file names (``000016.png``); an int i means ``{i:06d}.png``."""
    if isinstance(value, bool):
        raise ValueError(f"bad background {value!r}")
    if isinstance(value, int):
        return f"{value:06d}.png"
    return str(value)


@dataclass(frozen=True)
class Selector:
    """One axis (objects or backgrounds) of a split or drop rule."""

    kind: str  # "ids" | "all" | "rest" | "same_as" | "categories" | "fraction"
    ids: frozenset = frozenset()
    categories: frozenset[Category] = frozenset()
    fraction: float = 0.0
    offset: float = 0.0
    seed: int = 0
    same_as: str = ""

    @property
    def names_explicitly(self) -> bool:
        """Whether this selector counts as *naming* ids for another split's ``rest``."""
        return self.kind in ("ids", "categories", "fraction")


@dataclass(frozen=True)
class SplitRule:
    name: str
    role: str | None
    objects: Selector
    backgrounds: Selector
    backgrounds_per_object: int | None = None  # None: every background the selectors give


@dataclass(frozen=True)
class DropRule:
    objects: Selector
    backgrounds: Selector


@functools.lru_cache(maxsize=65536)
def _draw(seed: int, key: "int | str") -> float:
    """Uniform [0,1) draw depending only on (seed, key): stable across runs and platforms."""
    k = key if isinstance(key, int) else zlib.crc32(str(key).encode("utf-8"))
    return float(np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), int(k)]))).random())


@dataclass(frozen=True)
class Protocol:
    """A loaded, statically validated split protocol (frozen, hashable rules)."""

    name: str
    splits: tuple[str, ...]
    rules: tuple[SplitRule, ...]
    drops: tuple[DropRule, ...]
    path: Path | None = None
    description: str = ""
    universe_objects: tuple[int, ...] | None = None
    universe_backgrounds: tuple[str, ...] | None = None
    categories: tuple[tuple[int, Category], ...] = ()  # optional id -> category table from the file
    source: dict | None = field(default=None, hash=False, compare=False)  # the parsed TOML, recorded in dataset cards

    # ---- assignment -------------------------------------------------------------------------
    def _category(self, object_id: int, category: "Category | str | int | None") -> Category | None:
        if category is not None:
            return Category.parse(category)
        return dict(self.categories).get(int(object_id))

    def _selects(self, sel: Selector, axis: str, key: "int | str", category: Category | None) -> bool:
        if sel.kind == "all":
            return True
        if sel.kind == "ids":
            return key in sel.ids
        if sel.kind == "same_as":
            target = self._rule(sel.same_as)
            return self._selects(getattr(target, axis), axis, key, category)
        if sel.kind == "rest":
            for other in self.rules:
                osel = getattr(other, axis)
                if osel is not sel and osel.names_explicitly and self._selects(osel, axis, key, category):
                    return False
            return True
        if sel.kind in ("categories", "fraction"):
            if sel.categories:
                if category is None:
                    raise ChocaffError(
                        f"object {key}: the protocol selects by category but no category is known for it",
                        self.path,
                    )
                if category not in sel.categories:
                    return False
            if sel.kind == "fraction":
                u = _draw(sel.seed, key)
                return sel.offset <= u < sel.offset + sel.fraction
            return True
        raise AssertionError(sel.kind)

    def _rule(self, name: str) -> SplitRule:
        for r in self.rules:
            if r.name == name:
                return r
        raise ChocaffError(f"unknown split {name!r}", self.path)

    def matches(self, object_id: int, background: "str | int", category=None) -> tuple[tuple[str, ...], bool]:
        """(splits whose rules take this frame, whether a drop rule takes it)."""
        bg = background_name(background)
        cat = self._category(object_id, category)
        hits = tuple(
            r.name
            for r in self.rules
            if self._selects(r.objects, "objects", int(object_id), cat)
            and self._selects(r.backgrounds, "backgrounds", bg, cat)
        )
        dropped = any(
            self._selects(d.objects, "objects", int(object_id), cat) and self._selects(d.backgrounds, "backgrounds", bg, cat)
            for d in self.drops
        )
        return hits, dropped

    def assign(self, object_id: int, background: "str | int", category: "Category | str | int | None" = None) -> str | None:
        """The split of one frame, or None when a drop rule removes it.

        A frame no split takes, or one two splits take, is a protocol error.
        `category` is only needed for protocols that select by category.
        """
        hits, dropped = self.matches(object_id, background, category)
        if dropped:
            return None
        if len(hits) == 1:
            return hits[0]
        bg = background_name(background)
        if not hits:
            raise ChocaffError(f"frame (object {object_id}, background {bg}) is in no split and not dropped", self.path)
        raise ChocaffError(f"frame (object {object_id}, background {bg}) is in several splits: {', '.join(hits)}", self.path)

    def role(self, split: str) -> str | None:
        return self._rule(split).role

    def pairs(self, object_ids: "Iterable[int] | Mapping[int, Any]", backgrounds: "Iterable[str | int]",
              categories: "Mapping[int, Category | str | int] | None" = None) -> list[tuple[int, str, str]]:
        """The (object, background, split) pairs to render, in object then background order: every frame
        `assign` keeps, thinned to `backgrounds_per_object` where a split asks for it."""
        cats = _categories_of(object_ids, categories)
        bgs = sorted({background_name(b) for b in backgrounds})
        out: list[tuple[int, str, str]] = []
        for o in sorted({int(o) for o in object_ids}):
            by_split: dict[str, list[str]] = {}
            for b in bgs:
                s = self.assign(o, b, cats.get(o))
                if s is not None:
                    by_split.setdefault(s, []).append(b)
            keep: set[tuple[str, str]] = set()
            for s, names in by_split.items():
                k = self._rule(s).backgrounds_per_object
                if k is not None and len(names) > k:
                    seed = zlib.crc32(f"{s}/{o}".encode("utf-8"))
                    names = sorted(names, key=lambda b: (_draw(seed, b), b))[:k]
                keep.update((s, b) for b in names)
            out.extend((o, b, s) for b in bgs for s in self.splits if (s, b) in keep)
        return out

    def splits_with_role(self, role: str) -> tuple[str, ...]:
        return tuple(r.name for r in self.rules if r.role == role)

    # ---- validation ---------------------------------------------------------------------------
    def resolve(
        self,
        object_ids: "Iterable[int] | Mapping[int, Any]",
        backgrounds: "Iterable[str | int]",
        categories: "Mapping[int, Category | str | int] | None" = None,
    ) -> dict[str, list[tuple[int, str]]]:
        """Split name (or "dropped") -> sorted frames, for a concrete universe; validates first. Frames a
        split's `backgrounds_per_object` leaves out are in no list."""
        self.validate(object_ids, backgrounds, categories)
        cats = _categories_of(object_ids, categories)
        out: dict[str, list[tuple[int, str]]] = {s: [] for s in self.splits}
        out["dropped"] = []
        kept = set(self.pairs(object_ids, backgrounds, categories))
        for o in sorted({int(o) for o in object_ids}):
            for b in sorted({background_name(b) for b in backgrounds}):
                s = self.assign(o, b, cats.get(o))
                if s is None:
                    out["dropped"].append((o, b))
                elif (o, b, s) in kept:
                    out[s].append((o, b))
        return out

    def validate(
        self,
        object_ids: "Iterable[int] | Mapping[int, Any]",
        backgrounds: "Iterable[str | int]",
        categories: "Mapping[int, Category | str | int] | None" = None,
    ) -> None:
        """Check the hold-out rules and full coverage over every (object, background) frame.

        `object_ids` may be a mapping id -> category (then `categories` is not needed).
        Raises ChocaffError naming the offending ids and the protocol file.
        """
        cats = _categories_of(object_ids, categories)
        objs = sorted({int(o) for o in object_ids})
        bgs = sorted({background_name(b) for b in backgrounds})
        taken_obj: dict[str, set[int]] = {s: set() for s in self.splits}
        taken_bg: dict[str, set[str]] = {s: set() for s in self.splits}
        unassigned: list[tuple[int, str]] = []
        multiple: list[tuple[int, str, tuple[str, ...]]] = []
        for o in objs:
            cat = cats.get(o)
            if cat is None:
                cat = dict(self.categories).get(o)
            for b in bgs:
                hits, dropped = self.matches(o, b, cat)
                if dropped:
                    continue
                if not hits:
                    unassigned.append((o, b))
                    continue
                if len(hits) > 1:
                    multiple.append((o, b, hits))
                for h in hits:
                    taken_obj[h].add(o)
                    taken_bg[h].add(b)
        self._check_holdout(taken_obj, taken_bg)
        if multiple:
            shown = "; ".join(f"object {o} x {b} in {'+'.join(h)}" for o, b, h in multiple[:6])
            raise ChocaffError(f"{len(multiple)} frames are in more than one split ({shown}{' ...' if len(multiple) > 6 else ''})", self.path)
        if unassigned:
            o_ids = sorted({o for o, _ in unassigned})
            b_ids = sorted({b for _, b in unassigned})
            raise ChocaffError(
                f"{len(unassigned)} frames are in no split and not dropped (objects {_fmt(o_ids)}; backgrounds {_fmt(b_ids)})",
                self.path,
            )

    def check_frames(self, frames: "Iterable[tuple[int, str | int, Category | str | int | None]]") -> dict[tuple[int, str], str | None]:
        """Assign the (object, background, category) frames a dataset actually has; validate them.

        Unlike validate() this does not ask for the full object x background product,
        so a partial dataset (a few objects, a subset of backgrounds) can be re-split.
        Returns (object, background) -> split (None = dropped).
        """
        out: dict[tuple[int, str], str | None] = {}
        taken_obj: dict[str, set[int]] = {s: set() for s in self.splits}
        taken_bg: dict[str, set[str]] = {s: set() for s in self.splits}
        bad: list[str] = []
        for o, b, cat in frames:
            key = (int(o), background_name(b))
            if key in out:
                continue
            hits, dropped = self.matches(key[0], key[1], cat)
            if not dropped and len(hits) != 1:
                bad.append(f"object {key[0]} x {key[1]} in {'+'.join(hits) if hits else 'no split'}")
            for h in hits:
                taken_obj[h].add(key[0])
                taken_bg[h].add(key[1])
            out[key] = None if dropped else (hits[0] if hits else None)
        self._check_holdout(taken_obj, taken_bg)
        if bad:
            raise ChocaffError(f"{len(bad)} frames not in exactly one split ({'; '.join(bad[:6])}{' ...' if len(bad) > 6 else ''})", self.path)
        return out

    def _check_holdout(self, taken_obj: dict[str, set], taken_bg: dict[str, set]) -> None:
        train = self.splits_with_role("training")
        val = self.splits_with_role("validation")
        for s in self.splits_with_role("test_instances"):
            for t in train + val:
                bad = sorted(taken_obj[s] & taken_obj[t])
                if bad:
                    raise ChocaffError(f"test_instances objects {_fmt(bad)} (split {s}) also appear in {t}", self.path)
        for s in self.splits_with_role("test_background"):
            for t in train:
                bad = sorted(taken_bg[s] & taken_bg[t])
                if bad:
                    raise ChocaffError(f"test_background backgrounds {_fmt(bad)} (split {s}) also appear in {t}", self.path)

    def counts(self, object_ids, backgrounds, images_per_pair: int = 1, categories=None) -> dict[str, int]:
        """Images per split for a universe where each (object, background) pair has `images_per_pair` frames."""
        res = self.resolve(object_ids, backgrounds, categories)
        return {k: len(v) * images_per_pair for k, v in res.items()}

    def to_json(self) -> dict[str, Any]:
        """What a dataset card records: the name, the file name and the parsed file."""
        return {"name": self.name, "file": self.path.name if self.path else None, "splits": list(self.splits), "source": self.source}


def _categories_of(object_ids, categories) -> dict[int, Category]:
    out: dict[int, Category] = {}
    if isinstance(object_ids, Mapping):
        for k, v in object_ids.items():
            if v is not None:
                out[int(k)] = Category.parse(v)
    if categories:
        for k, v in categories.items():
            out[int(k)] = Category.parse(v)
    return out


def _fmt(ids: list) -> str:
    shown = ", ".join(str(i) for i in ids[:12])
    return shown + (f" ... ({len(ids)} in all)" if len(ids) > 12 else "")


# ---- loading ------------------------------------------------------------------------------------


def protocol_path(path_or_name: "str | Path") -> Path:
    """A bare name ("choc_aff") resolves in the bundled manifests folder; anything else is a path."""
    p = Path(path_or_name)
    if p.suffix == "" and len(p.parts) == 1:
        from chocaff.core.assets import manifests_dir

        try:
            return manifests_dir() / f"{p.name}.toml"
        except FileNotFoundError as exc:
            raise ChocaffError(str(exc), p) from None
    return p


def read_protocol(path_or_name: "str | Path") -> Protocol:
    """Parse and statically validate a protocol file; raise ChocaffError naming the file otherwise."""
    path = protocol_path(path_or_name)
    data = read_toml_or_json(path, "protocol file")
    proto = parse_protocol(data, path)
    _static_check(proto)
    return proto


def parse_protocol(data: dict, path: "Path | None" = None) -> Protocol:
    def fail(msg: str) -> NoReturn:
        raise ChocaffError(msg, path)

    known = {"name", "description", "universe", "split", "drop", "categories"}
    extra = sorted(set(data) - known)
    if extra:
        fail(f"unknown top-level keys {extra} (expected {sorted(known)})")
    splits_raw = data.get("split")
    if not isinstance(splits_raw, list) or not splits_raw:
        fail("no [[split]] tables")
    rules: list[SplitRule] = []
    for n, s in enumerate(splits_raw, 1):
        if not isinstance(s, dict) or not isinstance(s.get("name"), str) or not s["name"]:
            fail(f"split #{n} needs a name")
        name = safe_name(s["name"], f"split #{n}: name", path)  # it becomes a folder name
        bad = sorted(set(s) - {"name", "role", "objects", "backgrounds", "backgrounds_per_object", "description"})
        if bad:
            fail(f"split {name!r}: unknown keys {bad}")
        role = s.get("role", name if name in ROLES else None)
        if role is not None and role not in ROLES:
            fail(f"split {name!r}: unknown role {role!r} (expected one of {', '.join(ROLES)})")
        if "objects" not in s or "backgrounds" not in s:
            fail(f"split {name!r} needs both objects and backgrounds")
        per = s.get("backgrounds_per_object")
        if per is not None and (not isinstance(per, int) or isinstance(per, bool) or per < 1):
            fail(f"split {name!r}: backgrounds_per_object must be a whole number >= 1, got {per!r}")
        rules.append(
            SplitRule(name, role, _selector(s["objects"], "objects", name, fail), _selector(s["backgrounds"], "backgrounds", name, fail),
                      per)
        )
    names = [r.name for r in rules]
    dup = sorted({x for x in names if names.count(x) > 1})
    if dup:
        fail(f"split names repeated: {dup}")
    for r in rules:
        for axis in ("objects", "backgrounds"):
            sel: Selector = getattr(r, axis)
            seen = [r.name]
            while sel.kind == "same_as":
                if sel.same_as not in names:
                    fail(f"split {r.name!r}: {axis} same_as unknown split {sel.same_as!r}")
                if sel.same_as in seen:
                    fail(f"split {r.name!r}: {axis} same_as forms a cycle ({' -> '.join(seen + [sel.same_as])})")
                seen.append(sel.same_as)
                sel = getattr(next(x for x in rules if x.name == sel.same_as), axis)
    drops = []
    for n, d in enumerate(data.get("drop", []) or [], 1):
        if not isinstance(d, dict) or set(d) - {"objects", "backgrounds", "reason"}:
            fail(f"drop #{n}: expected keys objects, backgrounds (and reason)")
        drops.append(
            DropRule(
                _selector(d.get("objects", "all"), "objects", f"drop #{n}", fail),
                _selector(d.get("backgrounds", "all"), "backgrounds", f"drop #{n}", fail),
            )
        )
        if any(x.kind in ("rest", "same_as") for x in (drops[-1].objects, drops[-1].backgrounds)):
            fail(f"drop #{n}: rest/same_as are not allowed in drops")
    uo = ub = None
    universe = data.get("universe", {}) or {}
    if universe:
        if set(universe) - {"objects", "backgrounds"}:
            fail("universe: expected keys objects, backgrounds")
        if "objects" in universe:
            uo = tuple(sorted(_universe_objects(universe["objects"], fail)))
        if "backgrounds" in universe:
            ub = tuple(sorted(_universe_backgrounds(universe["backgrounds"], fail)))
    cats: dict[int, Category] = {}
    for cname, ids in (data.get("categories") or {}).items():
        try:
            c = Category.parse(cname)
        except ValueError as exc:
            fail(f"categories: {exc}")
        for i in _int_list(ids, f"categories.{cname}", fail):
            if i in cats and cats[i] != c:
                fail(f"categories: object {i} listed as {cats[i].label} and {c.label}")
            cats[i] = c
    return Protocol(
        name=str(data.get("name") or (path.stem if path else "protocol")),
        splits=tuple(names),
        rules=tuple(rules),
        drops=tuple(drops),
        path=path,
        description=str(data.get("description", "")),
        universe_objects=uo,
        universe_backgrounds=ub,
        categories=tuple(sorted(cats.items())),
        source=data,
    )


def _int_list(v, where: str, fail) -> list[int]:
    if not isinstance(v, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in v):
        fail(f"{where}: expected a list of integer ids, got {v!r}")
    return list(v)


def _bg_list(v, where: str, fail) -> list[str]:
    if not isinstance(v, list) or not all(isinstance(i, (int, str)) and not isinstance(i, bool) for i in v):
        fail(f"{where}: expected a list of background file names, got {v!r}")
    return [background_name(i) for i in v]


def _selector(v, axis: str, where: str, fail) -> Selector:
    lister = _int_list if axis == "objects" else _bg_list
    if isinstance(v, str):
        if v not in _SPECIAL:
            fail(f"{where}: {axis} = {v!r} (expected a list, 'all', 'rest' or a table)")
        return Selector(kind=v)
    if isinstance(v, list):
        return Selector(kind="ids", ids=frozenset(lister(v, f"{where}.{axis}", fail)))
    if not isinstance(v, dict):
        fail(f"{where}: {axis} must be a list, 'all', 'rest' or a table")
    keys = set(v)
    if keys == {"same_as"}:
        return Selector(kind="same_as", same_as=str(v["same_as"]))
    if keys == {"ids"}:
        return Selector(kind="ids", ids=frozenset(lister(v["ids"], f"{where}.{axis}.ids", fail)))
    allowed = {"categories", "fraction", "seed", "offset"} if axis == "objects" else {"fraction", "seed", "offset"}
    if not keys or keys - allowed:
        fail(f"{where}: {axis} table keys {sorted(keys)} not understood (expected same_as, ids or {sorted(allowed)})")
    cats: frozenset[Category] = frozenset()
    if "categories" in v:
        if not isinstance(v["categories"], list) or not v["categories"]:
            fail(f"{where}: categories must be a non-empty list")
        try:
            cats = frozenset(Category.parse(c) for c in v["categories"])
        except ValueError as exc:
            fail(f"{where}: {exc}")
    if "fraction" not in v:
        if keys - {"categories"}:
            fail(f"{where}: seed/offset need a fraction")
        return Selector(kind="categories", categories=cats)
    frac, off, seed = v["fraction"], v.get("offset", 0.0), v.get("seed", 0)
    if not isinstance(frac, (int, float)) or isinstance(frac, bool) or not 0 <= frac <= 1:
        fail(f"{where}: fraction must be a number in [0, 1], got {frac!r}")
    if not isinstance(off, (int, float)) or isinstance(off, bool) or not 0 <= off <= 1 or off + frac > 1 + 1e-12:
        fail(f"{where}: offset must be in [0, 1 - fraction], got {off!r}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        fail(f"{where}: seed must be a non-negative integer, got {seed!r}")
    return Selector(kind="fraction", categories=cats, fraction=float(frac), offset=float(off), seed=seed)


def _universe_objects(v, fail) -> list[int]:
    if isinstance(v, dict) and set(v) == {"range"}:
        r = v["range"]
        if not (isinstance(r, list) and len(r) == 2 and all(isinstance(i, int) for i in r) and r[0] <= r[1]):
            fail("universe.objects.range must be [start, stop]")
        return list(range(r[0], r[1]))
    return _int_list(v, "universe.objects", fail)


def _universe_backgrounds(v, fail) -> list[str]:
    if isinstance(v, dict) and set(v) == {"count"}:
        if not isinstance(v["count"], int) or v["count"] < 0:
            fail("universe.backgrounds.count must be a non-negative integer")
        return [background_name(i) for i in range(v["count"])]
    return _bg_list(v, "universe.backgrounds", fail)


def _static_check(p: Protocol) -> None:
    """Validate at load time: on the declared universe, else on a probe universe.

    The probe is every id the file names plus one id it does not name on each
    axis that uses all/rest, which stands for "any other object/background".
    """
    objs = list(p.universe_objects) if p.universe_objects is not None else None
    bgs = list(p.universe_backgrounds) if p.universe_backgrounds is not None else None
    if objs is None or bgs is None:
        sels = [(r.objects, r.backgrounds) for r in p.rules] + [(d.objects, d.backgrounds) for d in p.drops]
        if objs is None:
            named_o = set().union(*(s[0].ids for s in sels))
            if any(s[0].kind in ("categories", "fraction") for s in sels) and not p.categories:
                # category/fraction selectors need the real universe: validate() checks them later
                objs = None
            else:
                objs = sorted(named_o | set(dict(p.categories)))
                if any(s[0].kind in _SPECIAL for s in sels) or any(s[0].kind == "fraction" for s in sels):
                    objs.append(max(objs, default=-1) + 1_000_003)
        if bgs is None:
            bgs = sorted(set().union(*(s[1].ids for s in sels)))
            if any(s[1].kind in _SPECIAL + ("fraction",) for s in sels):
                bgs.append("<any other background>")
    if objs is None:
        return
    if any(r.objects.categories for r in p.rules) and any(o not in dict(p.categories) for o in objs):
        return  # categories unknown for some ids: checked by validate() on the real universe
    p.validate(objs, bgs)


__getattr__ = renamed(__name__, {"load_protocol": "read_protocol"})  # 0.1's verbs, for one release
