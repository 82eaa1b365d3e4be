"""Which labelled USD file is CHOC object N: a folder scan by customData, or a mapping file.

A folder is matched by the `object_id` each file records (label-mesh
`--object-id`), never by file name, so files can be named freely. A mapping
file (JSON `{"29": "cup.usdc"}` or TOML `[objects] 29 = "cup.usdc"`, paths
relative to the mapping file) pins the choice explicitly.

Files that record no id (written by another tool, or by an older chocaff) get
one by the rule of `assign_object_ids`, the same rule `label-mesh` uses when no
`--object-id` is given: a user's container should be rendered without the user
having to know CHOC's numbering, and the same folder must always get the same ids.
"""

from __future__ import annotations

from chocaff._compat import renamed

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable, Mapping

from chocaff.core.errors import ChocaffError
from chocaff.core.jsonio import read_toml_or_json
from chocaff.core.limits import GRASPS_PER_OBJECT, MAX_OBJECT_ID, check_object_id

USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")


#: The first id given to a container that brings none. Above CHOC's 48 objects (0..47) with room to spare, and
#: since an object's grasps are numbered 6 x id + 0..5 (chocaff.hands.grasps.bundled_id), its grasps (6000 up)
#: stay clear of the bundled grasp table (0..287) and of any CHOC-sized one.
OWN_ID_BASE = 1000


def assign_object_ids(names: Iterable[str], taken: Iterable[int] = (), grasp_ids: Iterable[int] = (),
                      base: int = OWN_ID_BASE) -> dict[str, int]:
    """Ids for files that record none: in sorted name order, each the lowest id >= `base` that no other file
    uses (`taken`) and whose six grasp ids (6 x id + 0..5) are not in the grasp table in use (`grasp_ids`).
    Sorted names and nothing random: the same folder always gets the same ids."""
    used = {int(i) for i in taken}
    grasps = {int(g) for g in grasp_ids}
    out: dict[str, int] = {}
    nxt = int(base)
    for name in sorted(set(names)):
        while nxt in used or any(GRASPS_PER_OBJECT * nxt + k in grasps for k in range(GRASPS_PER_OBJECT)):
            nxt += 1
        if nxt > MAX_OBJECT_ID:
            raise ChocaffError(f"no free object id left for {name} (ids stop at {MAX_OBJECT_ID:,}, "
                               "chocaff.core.limits)")
        out[name] = nxt
        used.add(nxt)
    return out


@dataclass(frozen=True)
class LabelLibrary:
    """object id -> labelled USD path (absolute). `unnumbered`: labelled files of a folder that record no
    object id (not placed until `numbered` gives them ids); `assigned`: file name (relative to the folder,
    POSIX) -> the id `numbered` gave it."""

    source: Path
    paths: Mapping[int, Path]
    unnumbered: tuple[Path, ...] = ()
    assigned: Mapping[str, int] = field(default_factory=dict)

    def path_for(self, object_id: int) -> Path:
        try:
            return self.paths[int(object_id)]
        except KeyError:
            raise ChocaffError(f"no labelled mesh for CHOC object id {object_id}", self.source) from None

    def missing(self, object_ids: Iterable[int]) -> list[int]:
        return sorted({int(i) for i in object_ids} - set(self.paths))

    def require(self, object_ids: Iterable[int]) -> None:
        """Raise naming every id without a labelled mesh."""
        missing = self.missing(object_ids)
        if missing:
            raise ChocaffError(f"no labelled mesh for CHOC object id(s) {', '.join(map(str, missing))}", self.source)

    def to_json(self) -> dict[str, str]:
        return {str(k): str(v) for k, v in sorted(self.paths.items())}

    def numbered(self, *, taken: Iterable[int] = (), grasp_ids: Iterable[int] = ()) -> "LabelLibrary":
        """This library with ids for its unnumbered files (`assign_object_ids`): clear of the ids its files
        record, of `taken` (e.g. the grasp table's objects) and of the grasp ids `grasp_ids`."""
        if not self.unnumbered:
            return self
        names = {_name(self.source, p): p for p in self.unnumbered}
        ids = assign_object_ids(names, taken={*self.paths, *(int(t) for t in taken)}, grasp_ids=grasp_ids)
        paths = dict(self.paths)
        paths.update({oid: names[name] for name, oid in ids.items()})
        return replace(self, paths=dict(sorted(paths.items())), unnumbered=(), assigned=ids)


    def with_ids(self, assigned: Mapping[str, int], record: "Path | None" = None) -> "LabelLibrary":
        """This library with the ids a run gave its unnumbered files (`assigned`: file name -> id, as the run's
        dataset card records it; `record` names that card in errors), for readers of that run's output."""
        if not assigned:
            return replace(self, unnumbered=())
        names = {_name(self.source, p): p for p in self.unnumbered}
        paths = dict(self.paths)
        for name, oid in sorted(assigned.items()):
            if name not in names:
                raise ChocaffError(f"{name} (object {oid} in the run's record) is no longer a file without an id "
                                   f"in {self.source}", record)
            claim(paths, int(oid), names[name], record or self.source)
        return replace(self, paths=dict(sorted(paths.items())), unnumbered=(), assigned=dict(assigned))


def _name(folder: Path, path: Path) -> str:
    """How a run names a file of its objects folder: relative, POSIX (the key ids are assigned by)."""
    return Path(path).relative_to(folder).as_posix()


def usd_files(folder: Path, *, recursive: bool = True) -> list[Path]:
    """The USD files a folder scan reads (sorted, hidden files left out; `recursive`: subfolders too)."""
    found = Path(folder).rglob("*") if recursive else Path(folder).iterdir()
    return sorted(p for p in found if p.suffix.lower() in USD_SUFFIXES and p.is_file() and not p.name.startswith("."))


def recorded_id(path: Path, info: Mapping) -> int | None:
    """The object id a file's customData records (None: none), or a one-line error naming the file."""
    oid = info.get("object_id")
    if oid is None:
        return None
    return check_object_id(oid, "customData object_id", path)


def claim(found: dict[int, Path], oid: int, path: Path, where: Path) -> None:
    """Record that `path` is object `oid`; two files claiming one id is an error naming both."""
    if oid in found and found[oid] != path:
        raise ChocaffError(f"CHOC object id {oid} is recorded by two files: {found[oid]} and {path}", where)
    found[oid] = path


def _scan_folder(folder: Path, *, unnumbered_ok: bool) -> LabelLibrary:
    from chocaff.mesh.usd_io import read_usd_info

    folder = folder.resolve()
    found: dict[int, Path] = {}
    unnumbered: list[Path] = []
    for path in usd_files(folder):
        oid = recorded_id(path, read_usd_info(path))
        if oid is None:
            unnumbered.append(path.resolve())  # numbered by the caller, or (CHOC frames name ids) left out
            continue
        claim(found, oid, path.resolve(), folder)
    if not found and not (unnumbered_ok and unnumbered):
        raise ChocaffError("no labelled USD file with a CHOC object id (label-mesh --object-id) in this folder", folder)
    return LabelLibrary(folder, found, tuple(unnumbered) if unnumbered_ok else ())


def _read_mapping(path: Path) -> LabelLibrary:
    data = read_toml_or_json(path, "label mapping", expect=None)
    if isinstance(data, dict) and isinstance(data.get("objects"), dict):
        data = data["objects"]
    if not isinstance(data, dict) or not data:
        raise ChocaffError("label mapping must map CHOC object ids to USD files", path)
    found: dict[int, Path] = {}
    by_file: dict[Path, int] = {}
    for key, value in data.items():
        try:
            oid = int(key)
        except ValueError:
            raise ChocaffError(f"label mapping key {key!r} is not an object id", path) from None
        check_object_id(oid, f"label mapping key {key!r}", path)
        if oid in found:
            raise ChocaffError(f"CHOC object id {oid} is mapped twice", path)
        if not isinstance(value, str):
            raise ChocaffError(f"object {oid}: expected a file path, found {value!r}", path)
        target = (path.parent / value).resolve()
        if not target.is_file():
            raise ChocaffError(f"object {oid}: labelled mesh {value} not found", path)
        if target in by_file:
            raise ChocaffError(f"{value} is mapped to objects {by_file[target]} and {oid}", path)
        found[oid] = target
        by_file[target] = oid
    return LabelLibrary(path.resolve(), found)


def read_label_library(path: "str | Path", *, unnumbered_ok: bool = False) -> LabelLibrary:
    """A folder of labelled USD files, or a .json/.toml mapping file. `unnumbered_ok`: a folder's files that
    record no object id are kept in `unnumbered` (for `numbered`) rather than left out, and a folder of only
    such files is no error (`render --objects`); CHOC frames name their ids, so `render --choc` leaves it off."""
    path = Path(path)
    if path.is_dir():
        return _scan_folder(path, unnumbered_ok=unnumbered_ok)
    if path.is_file() and path.suffix.lower() in (".json", ".toml"):
        return _read_mapping(path)
    if path.is_file():
        raise ChocaffError("--labels must be a folder of labelled USD files or a .json/.toml mapping", path)
    raise ChocaffError("labels folder or mapping file not found", path)


__getattr__ = renamed(__name__, {"load_label_library": "read_label_library"})  # 0.1's verbs, for one release
