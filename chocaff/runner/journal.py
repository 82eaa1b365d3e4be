"""The resume journal, OUT/.chocaff-journal/journal.jsonl: which frames are done, and whether they still are.

Why: a long run must survive being stopped. The driver is the only writer
(append-only JSONL, flushed per frame); a frame is journalled only after its
worker has renamed every file into place, so on the next run a journalled frame
whose files still hash to the recorded sha256 is complete and is skipped.
Temporary files a killed run left behind are removed before anything is redone.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
from pathlib import Path
from typing import Any, Iterable

from chocaff.core import atomic
from chocaff.core.images import sha256_file
from chocaff.core.folder_lock import acquire
from chocaff.runner.records import FrameOutcome
from chocaff.runner.shards import index_key

JOURNAL_DIR = ".chocaff-journal"
JOURNAL_FILE = "journal.jsonl"
JOURNAL_VERSION = 1

#: Temporary names a killed run may leave: chocaff.core.atomic's ".<stem>.<8 random chars>.tmp<suffix>",
#: and the hard-link staging names ".<stem>.<hex pid>.tmp<suffix>" / ".<stem>.<hex pid>.lnk<suffix>".
_TMP_NAME = re.compile(r"^\..+\.([a-z0-9_]{8}\.tmp|[0-9a-f]+\.(tmp|lnk))(\.[^.]+)?$")


class Journal:
    """OUT/.chocaff-journal/journal.jsonl: the frames completed so far, one JSON line each.

    Only the driver writes it. A torn last line (a killed driver) is dropped when
    the journal is reopened, and the file is compacted then, so appends always
    start on a fresh line.
    """

    def __init__(self, out: Path, fingerprint: str | None, *, resume: bool) -> None:
        self.dir = out / JOURNAL_DIR
        self.path = self.dir / JOURNAL_FILE
        self.fingerprint = fingerprint
        self.dir.mkdir(parents=True, exist_ok=True)
        # the output folder's one writer (re-entrant inside `render`'s own hold, taken before its first write)
        self._lock = acquire(out)
        lock_warning = self._lock.warning
        self.warnings: tuple[str, ...] = (lock_warning,) if lock_warning else ()
        self.entries: dict[str, str] = self._load() if resume else {}
        header = {"kind": "header", "version": JOURNAL_VERSION, "fingerprint": fingerprint}
        lines = [_dumps(header)] + [self.entries[k] for k in sorted(self.entries, key=index_key)]
        atomic.write_text(self.path, "".join(lines))
        self._fh = open(self.path, "a", encoding="utf-8")

    def _load(self) -> dict[str, str]:
        """frame -> its journal line (kept as text: a parsed row costs several times more memory)."""
        if not self.path.is_file():
            return {}
        entries: dict[str, str] = {}
        with open(self.path, encoding="utf-8", errors="replace") as fh:
            for n, line in enumerate(fh):
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a torn line from a killed driver
                if not isinstance(row, dict):
                    continue
                kind, frame = row.get("kind"), row.get("frame")
                if kind == "header":
                    if n == 0 and (row.get("version") != JOURNAL_VERSION or row.get("fingerprint") != self.fingerprint):
                        return {}  # another job configuration wrote these outputs: redo everything
                elif isinstance(frame, str) and kind in ("record", "empty"):
                    entries[frame] = line if line.endswith("\n") else line + "\n"
                elif isinstance(frame, str) and kind == "failure":
                    entries.pop(frame, None)  # a later failure supersedes an older completion
        return entries

    def entry(self, frame: str) -> dict[str, Any]:
        return json.loads(self.entries[frame])

    def append(self, outcome: FrameOutcome) -> None:
        if outcome.failure is not None:
            row: dict[str, Any] = {"kind": "failure", "frame": outcome.index, "failure": outcome.failure.to_json()}
        elif outcome.record is not None:
            row = {"kind": "record", "frame": outcome.index, "record": outcome.record.to_json()}
        else:
            row = {"kind": "empty", "frame": outcome.index}
        if outcome.extra_files:
            row["extra_files"] = dict(outcome.extra_files)
        self._fh.write(_dumps(row))
        self._fh.flush()
        if os.environ.get("CHOCAFF_FSYNC"):
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._fh.close()
        with contextlib.suppress(Exception):
            self._lock.close()


def _dumps(row: dict[str, Any]) -> str:
    return json.dumps(row, sort_keys=True) + "\n"


def entry_files(entry: dict[str, Any]) -> dict[str, str] | None:
    """rel path -> sha256 of everything a journalled frame wrote, None if it cannot be verified."""
    files: dict[str, str] = dict(entry.get("extra_files") or {})
    if entry["kind"] == "record":
        rec = entry.get("record") or {}
        paths, digests = rec.get("files") or {}, rec.get("sha256") or {}
        for kind, rel in paths.items():
            if kind not in digests:
                return None
            files[rel] = digests[kind]
    return files


def verified(out: Path, entry: dict[str, Any]) -> bool:
    """Every file a journalled frame wrote is still there with its recorded sha256."""
    files = entry_files(entry)
    if files is None:
        return False
    for rel, digest in files.items():
        path = out / rel
        try:
            if not path.is_file() or sha256_file(path) != digest:
                return False
        except OSError:
            return False
    return True


def remove_stray_temp_files(out: Path) -> int:
    """Delete chocaff.core.atomic temporary files a killed run left behind; return how many."""
    removed = 0
    for root, dirs, files in os.walk(out):
        dirs[:] = [d for d in dirs if d != JOURNAL_DIR]
        for name in files:
            if _TMP_NAME.match(name):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(os.path.join(root, name))
                    removed += 1
    return removed




def iter_journal(out: "str | Path") -> Iterable[dict[str, Any]]:
    """The journal's rows (for tools and tests); torn lines skipped."""
    path = Path(out) / JOURNAL_DIR / JOURNAL_FILE
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            rows.append(json.loads(line))
    return rows
