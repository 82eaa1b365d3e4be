"""DEVELOPERS.md's module map matches the tree: every module is named there, and every file it names exists.

Why: the map is how an engineer finds the one place for a fact; a module it omits is a room nobody knows of, a
file it names that is gone sends them looking for code that moved. Oracle: the file system.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAP = (ROOT / "DEVELOPERS.md").read_text()
#: Folders whose modules the map describes as a group ("one module per subcommand").
GROUPED = ("chocaff/commands",)


def _modules() -> list[Path]:
    out = []
    for pkg in ("chocaff", "renderers"):
        for p in sorted((ROOT / pkg).rglob("*.py")):
            rel = p.relative_to(ROOT)
            if p.name in ("__init__.py", "__main__.py") or rel.parent.as_posix().startswith(GROUPED):
                continue
            out.append(rel)
    return out


def test_every_module_is_in_the_map():
    missing = [m.as_posix() for m in _modules() if not re.search(rf"\b{re.escape(m.stem)}\b", MAP)]
    assert not missing, f"modules DEVELOPERS.md does not name: {missing}"


def test_every_file_the_map_names_exists():
    named = set(re.findall(r"`((?:chocaff/|renderers/)?[a-z_]+/[a-z_/]+\.py)`", MAP))
    gone = []
    for rel in sorted(named):
        candidates = [ROOT / rel, ROOT / "chocaff" / rel, ROOT / "renderers" / rel]
        if not any(c.is_file() for c in candidates):
            gone.append(rel)
    assert not gone, f"DEVELOPERS.md names files that do not exist: {gone}"


def test_the_tests_index_names_every_test_file_once():
    """tests/README.md's table says where each specification lives: every test file in it, exactly once."""
    index = (ROOT / "tests" / "README.md").read_text()
    files = sorted(p.stem for p in (ROOT / "tests").glob("test_*.py"))
    counts = {name: len(re.findall(rf"`{name}`", index)) for name in files}
    assert {n: c for n, c in counts.items() if c != 1} == {}
    named = set(re.findall(r"`(test_\w+)`", index))
    assert named <= set(files), f"named but missing: {sorted(named - set(files))}"
