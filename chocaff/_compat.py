"""Old import paths (chocaff < 0.2's flat modules), kept for one release.

chocaff 0.2 grouped its modules by pipeline stage (`chocaff.poses` became
`chocaff.choc.poses`, ...). So that scripts written against 0.1 keep working, an
import hook (`install()`, called by `chocaff/__init__.py`) answers an old name
with the new module itself -- the same object, so `isinstance` checks and
monkeypatching see one module -- and warns once with a DeprecationWarning
naming the new path. The three old modules whose names are now packages
(`chocaff.hands`, `chocaff.runner`, `chocaff.dataset`) forward their old
attributes through `moved()` in the package's `__init__`.

After 0.2, modules that did several jobs were split (`SPLIT`): the old module name
still imports, as a module whose every name is looked up, with a warning, in
the modules that now hold it; a module that kept its name but gave some of its
names away forwards them the same way (`moved()` as its `__getattr__`).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from typing import Any, Callable

#: old module -> new module
MOVED: dict[str, str] = {
    "chocaff.classes": "chocaff.core.classes", "chocaff.errors": "chocaff.core.errors",
    "chocaff.atomic": "chocaff.core.atomic", "chocaff.images": "chocaff.core.images",
    "chocaff.assets": "chocaff.core.assets", "chocaff.camera": "chocaff.core.camera",
    "chocaff.parallel": "chocaff.core.parallel",
    "chocaff.poses": "chocaff.choc.poses", "chocaff.choc_layout": "chocaff.choc.layout",
    "chocaff.meshio": "chocaff.mesh.meshio", "chocaff.labeller": "chocaff.mesh.labeller",
    "chocaff.overrides": "chocaff.mesh.overrides", "chocaff.usd_io": "chocaff.mesh.usd_io",
    "chocaff.labelled_mesh": "chocaff.mesh.labelled", "chocaff.library": "chocaff.mesh.library",
    "chocaff.label_library": "chocaff.mesh.label_library", "chocaff.mesh_preview": "chocaff.mesh.preview",
    "chocaff.grasp_fit": "chocaff.hands.fit", "chocaff.grasp_build": "chocaff.hands.build",
    "chocaff.grasps": "chocaff.hands.grasps",
    "chocaff.backgrounds": "chocaff.scene.backgrounds", "chocaff.sampler": "chocaff.scene.sampler",
    "chocaff.composite": "chocaff.scene.composite",
    "chocaff.render_choc": "chocaff.render.choc", "chocaff.render_new": "chocaff.render.new",
    "chocaff.report": "chocaff.render.report",
    "chocaff.protocol": "chocaff.dataset.protocol", "chocaff.manifest": "chocaff.dataset.manifest",
    "chocaff.crop": "chocaff.dataset.crop", "chocaff.check": "chocaff.dataset.check",
    "chocaff.contact_sheet": "chocaff.dataset.contact_sheet", "chocaff.export_coco": "chocaff.dataset.coco",
}


#: old module -> the modules its names went to, lowest layer first (split after 0.2: one job per module)
SPLIT: dict[str, tuple[str, ...]] = {
    "chocaff.runner.engine": (
        "chocaff.runner.records", "chocaff.runner.seeds", "chocaff.runner.shards",
        "chocaff.runner.disk", "chocaff.runner.attempt", "chocaff.runner.journal", "chocaff.runner.driver",
    ),
}


class _AliasLoader(importlib.abc.Loader):
    def __init__(self, new: str) -> None:
        self.new = new

    def create_module(self, spec):  # the new module itself, not a copy
        warnings.warn(f"{spec.name} is deprecated; import {self.new}", DeprecationWarning, stacklevel=2)
        return importlib.import_module(self.new)

    def exec_module(self, module) -> None:  # already executed under its new name
        pass


class _SplitLoader(importlib.abc.Loader):
    def __init__(self, new: tuple[str, ...]) -> None:
        self.new = new

    def create_module(self, spec):
        return None  # a plain, empty module

    def exec_module(self, module) -> None:
        module.__getattr__ = moved(module.__name__, *self.new)  # warns on each name's use, naming its new module


class _AliasFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        if fullname in SPLIT:
            return importlib.machinery.ModuleSpec(fullname, _SplitLoader(SPLIT[fullname]))
        new = MOVED.get(fullname)
        return None if new is None else importlib.machinery.ModuleSpec(fullname, _AliasLoader(new))


def install() -> None:
    """Register the old names (idempotent)."""
    if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
        sys.meta_path.append(_AliasFinder())


def moved(old: str, *new: str, renames: dict[str, str] | None = None) -> Callable[[str], Any]:
    """A module `__getattr__` for module `old` that forwards names it no longer holds to the first of the
    modules `new` that has them (`renames`: old name -> its name there), with a warning naming where."""

    def __getattr__(name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        target_name = (renames or {}).get(name, name)
        found = [(m, getattr(importlib.import_module(m), target_name)) for m in new
                 if hasattr(importlib.import_module(m), target_name)]
        if not found:
            raise AttributeError(f"module {old!r} has no attribute {name!r}")
        # the module that defines it, not one that imports it from there
        module, value = next(((m, v) for m, v in found if getattr(v, "__module__", None) == m), found[0])
        shown = name if target_name == name else f"{target_name} (was {name})"
        warnings.warn(f"{old}.{name} is deprecated; import {shown} from {module}", DeprecationWarning, stacklevel=2)
        return value

    return __getattr__


def renamed(module: str, names: dict[str, str]) -> Callable[[str], Any]:
    """A module `__getattr__` answering 0.1's `load_*`/`save_*` names with the `read_*`/`write_*` function, warning.

    0.2 reads files with `read_*` and writes them with `write_*`, everywhere; the old verbs work for one release.
    """

    def __getattr__(name: str) -> Any:
        new = names.get(name)
        if new is None:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        warnings.warn(f"{module}.{name} is deprecated; use {new}", DeprecationWarning, stacklevel=2)
        return getattr(sys.modules[module], new)

    return __getattr__
