"""Where chocaff reads and writes: paths from data files stay inside their root; outputs are usable folders.

Why this module exists: manifests, dataset cards, CHOC annotations, hash lists and protocols travel
with run folders that people pass around, so they are untrusted input. A manifest row naming
`training/../../../home/me/notes.png` must not make `split` hard-link, or `crop` read, a file outside
the dataset; a split called `../x` must not become a folder outside it; and a symbolic link to a
folder planted inside an output folder must not redirect a render's writes elsewhere. Every such
rule lives here, so each command applies the same rule and says the same one line.
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path, PurePosixPath

from chocaff.core.errors import ChocaffError

#: A split (folder) name: letters, digits, '_', '-', '.', not starting with '.' (so no '..', no hidden folders).
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}")


def safe_name(name: object, what: str, source: "str | Path | None") -> str:
    """`name` when it can be a folder directly under a root, else a one-line ChocaffError naming `source`."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ChocaffError(f"{what} {name!r} is not a plain folder name (letters, digits, _ - . only)", source)
    return name


def relative_parts(rel: object, *, source: "str | Path", row: "str | None" = None,
                   root: "str | Path" = "the dataset") -> tuple[str, ...]:
    """The parts of a relative path read from a data file, checked without touching the disk (cheap enough
    for every row of a manifest as it is read): refused, with one line naming `source` and `row`, are
    non-strings, empty paths, absolute paths (POSIX or Windows) and '..' parts."""
    where = f"{row}: " if row else ""
    if not isinstance(rel, str) or not rel.strip() or "\x00" in rel:
        raise ChocaffError(f"{where}path {rel!r} is not a relative file path", source)
    parts = PurePosixPath(rel.replace("\\", "/"))
    if parts.is_absolute() or re.match(r"[A-Za-z]:", rel) or ".." in parts.parts:
        raise ChocaffError(f"{where}path {rel!r} leaves the root (absolute or '..'); "
                           f"paths must stay inside {root}", source)
    return parts.parts


def inside(root: "str | Path", rel: object, *, source: "str | Path", row: "str | None" = None) -> Path:
    """`root / rel` for a relative path read from a data file; refuses anything that leaves `root`.

    Refused, with one line naming `source` (the file the path came from) and `row` (for example
    "line 12 (frame 000012), rgb"): what `relative_parts` refuses, and paths whose real location
    (symbolic links followed) is outside the real root.
    """
    where = f"{row}: " if row else ""
    root = Path(root)
    full = root.joinpath(*relative_parts(rel, source=source, row=row, root=root))
    real_root = os.path.realpath(root)
    real = os.path.realpath(full)
    if real != real_root and not real.startswith(real_root.rstrip(os.sep) + os.sep):
        raise ChocaffError(f"{where}path {rel!r} resolves outside {root} (through a symbolic link)", source)
    return full


def linked_folders(root: "str | Path") -> list[Path]:
    """Symbolic links to folders anywhere below `root` (root itself may be a link: the user chose it)."""
    found = []
    for dirpath, dirs, _files in os.walk(root):
        found += [Path(dirpath, d) for d in dirs if os.path.islink(os.path.join(dirpath, d))]
    return sorted(found)


def refuse_linked_folders(root: "str | Path") -> None:
    """One line when a folder inside an output folder is a symbolic link: chocaff never writes through one.

    (Symbolic links to *files* are harmless: every write renames a new file over the link.)
    """
    links = linked_folders(root)
    if links:
        more = f" (and {len(links) - 1} more)" if len(links) > 1 else ""
        raise ChocaffError(f"is a symbolic link to {os.readlink(links[0])}{more}; chocaff never writes through a "
                           "link inside its output folder: remove the link or choose another output folder", links[0])


def refuse_linked_path(root: "str | Path", path: "str | Path") -> Path:
    """`path` (a folder chocaff writes below `root`, e.g. a grasp cache beside a user's container) when no
    folder from `root` down to it is a symbolic link; else one line naming the link. Cheaper than
    `refuse_linked_folders` where `root` is the user's own folder, whose other links are none of chocaff's
    business: only the folders chocaff itself made and writes into are checked."""
    root, path = Path(root), Path(path)
    rel = path.relative_to(root)
    here = root
    for part in rel.parts:
        here = here / part
        if here.is_symlink():
            raise ChocaffError(f"is a symbolic link to {os.readlink(here)}; chocaff never reads or writes its own "
                               "files through a link it did not make: remove the link", here)
    return path


def check_output_dir(path: "str | Path", option: str = "--out") -> Path:
    """Refuse, before any work starts, an output folder that cannot be one; creates nothing.

    Caught: an existing regular file, a path under a file, and a place where nothing can be
    created (read-only file system, no permission; tried with a real temporary file, since
    permission bits do not tell for root or read-only mounts).
    """
    path = Path(path)
    existing = next((p for p in (path, *path.parents) if p.exists() or p.is_symlink()), None)
    if existing is None:
        existing = Path.cwd()
    if not existing.is_dir():
        what = "is a file, not a folder" if existing == path else f"lies under {existing}, which is a file"
        raise ChocaffError(f"{option}: {what}", path)
    try:
        fd, probe = tempfile.mkstemp(prefix=".chocaff-probe.", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise ChocaffError(f"{option}: cannot write in {existing} ({why})", path) from None
    return path


def make_output_dir(path: "str | Path", option: str = "--out") -> Path:
    """check_output_dir, then create the folder (one line, not a traceback, if that still fails), then
    refuse_linked_folders: every command that writes a folder tree makes it here."""
    path = check_output_dir(path, option)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ChocaffError(f"{option}: cannot create the folder ({exc.strerror or type(exc).__name__})", path) from None
    refuse_linked_folders(path)  # an output folder that already exists may hold links planted by others
    return path



def check_output_file(path: "str | Path", option: str = "--out") -> Path:
    """Refuse, before any work starts, an output file path that cannot be written (see check_output_dir)."""
    path = Path(path)
    if path.is_dir():
        raise ChocaffError(f"{option}: is a folder, expected a file name", path)
    existing = next((p for p in path.parents if p.exists() or p.is_symlink()), None)
    if existing is not None and not existing.is_dir():
        raise ChocaffError(f"{option}: lies under {existing}, which is a file", path)
    try:
        check_output_dir(path.parent, option)
    except ChocaffError as exc:
        raise ChocaffError(exc.problem, path) from None  # named by the file that cannot be written
    return path
