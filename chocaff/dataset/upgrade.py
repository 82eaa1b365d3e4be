"""`chocaff upgrade`: rewrite a dataset's palette class PNGs as plain 8-bit greyscale ids, in place.

chocaff <= 0.2 wrote `affordance/` and `label/` as indexed (palette) PNGs, which
OpenCV expands to BGR colours and Pillow's `convert("L")` to 0/76/255 (see
`chocaff.core.images`). The pixel ids are the same in both encodings, so the
upgrade decodes each palette file, checks it against its manifest sha256 first
(a file that changed since it was written is refused, never "upgraded"), writes
the greyscale bytes, updates the row's sha256, the manifests and the card's
manifest sha256s. A new-data root also gets `mixed-reality/affordance/` (hard
links to the split files), the CHOC-AFF release layout.

Crash safety, in three steps: (1) every new file is written beside its target
(`.<name>.upgrade.png`) and a journal `OUT/.chocaff-upgrade.json` records old and
new sha256 per file; (2) the new files are renamed over the old ones; (3)
manifests and card are rewritten from the journal and the journal removed. Run
it again after an interruption anywhere and it finishes the job: files already
renamed are recognised by their journalled sha256.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from chocaff.core import atomic
from chocaff.core.errors import ChocaffError
from chocaff.core.images import (PNG_PALETTE, encode_label_png, png_colour_type, read_image, sha256_bytes,
                                 sha256_file)
from chocaff.core.jsonio import read_json
from chocaff.core.paths import inside
from chocaff.dataset.manifest import (CARD_NAME, HASH_LIST, MANIFEST_NAME, FrameRecord, manifest_path,
                                      read_dataset_card, read_manifest, write_manifest)

CLASS_KINDS = ("affordance", "label")
JOURNAL = ".chocaff-upgrade.json"


@dataclass(frozen=True)
class UpgradeReport:
    converted: int  # class images rewritten by this run (or a run it finished)
    already: int  # class images that were greyscale already
    linked: int  # mixed-reality/affordance/ files made


def _temp(path: Path) -> Path:
    return path.with_name(f".{path.stem}.upgrade{path.suffix}")


def upgrade_dataset(root: "str | Path") -> UpgradeReport:
    """Upgrade in place (see the module docstring). Refused up front, with nothing written: a folder that is
    not writable, a dataset another chocaff run is writing, folders linked elsewhere, and rows or journal
    entries naming files outside the dataset."""
    from chocaff.core import folder_lock
    from chocaff.core.paths import make_output_dir

    root = Path(root)
    card = read_dataset_card(root)
    splits = [s for s in card["splits"] if manifest_path(root, s).is_file()]
    manifests = {s: read_manifest(manifest_path(root, s)) for s in splits}  # rows leaving the root: refused here
    make_output_dir(root, "dataset")  # writable (a read-only dataset: one line), and no linked folders in it
    with folder_lock.acquire(root):
        return _upgrade(root, card, manifests)


def _upgrade(root: Path, card: dict, manifests: dict[str, list[FrameRecord]]) -> UpgradeReport:
    splits = list(manifests)
    journal_path = root / JOURNAL
    journal: dict[str, dict[str, str]] = {}
    if journal_path.is_file():
        journal = read_json(journal_path, "upgrade journal", expect=dict).get("files", {})
        if not isinstance(journal, dict) or not all(
                isinstance(v, dict) and isinstance(v.get("old"), str) and isinstance(v.get("new"), str)
                for v in journal.values()):
            raise ChocaffError("upgrade journal must map files to their old and new sha256", journal_path)
        for listed in journal:
            inside(root, listed, source=journal_path)

    # 1. plan: every palette class image gets its greyscale bytes beside it, recorded in the journal
    already = 0
    for records in manifests.values():
        for r in records:
            for kind in CLASS_KINDS:
                rel = r.files.get(kind)
                if rel is None:
                    continue
                path = inside(root, rel, source=manifest_path(root, r.split), row=f"frame {r.index}, {kind}")
                if not path.is_file():
                    raise ChocaffError(f"class image missing (frame {r.split}/{r.index}); run chocaff check", path)
                data = path.read_bytes()
                digest = sha256_bytes(data)
                done = journal.get(rel)
                if done is not None and digest in (done["old"], done["new"]):
                    continue  # planned or renamed by an interrupted run
                if digest != r.sha256.get(kind):
                    raise ChocaffError(f"sha256 differs from the manifest row (frame {r.split}/{r.index}); "
                                       "not upgrading a changed file, run chocaff check", path)
                if png_colour_type(data) != PNG_PALETTE:
                    already += 1
                    continue
                new = encode_label_png(read_image(path, mode="label"))
                atomic.write_bytes(_temp(path), new)
                journal[rel] = {"old": digest, "new": sha256_bytes(new)}
    if journal:
        atomic.write_json(journal_path, {"files": journal})

    # 2. swap the files in
    for rel, shas in journal.items():
        path = inside(root, rel, source=journal_path)
        tmp = _temp(path)
        if tmp.is_file():
            if sha256_file(tmp) != shas["new"]:
                raise ChocaffError("upgrade temp file damaged; delete it and run chocaff upgrade again", tmp)
            os.replace(tmp, path)
        elif sha256_file(path) != shas["new"]:
            raise ChocaffError("neither the old nor the upgraded class image is in place", path)

    # 3. rows, manifests, card, then the journal goes
    changed = False
    for split, records in manifests.items():
        rows = []
        for r in records:
            sha = dict(r.sha256)
            for kind in CLASS_KINDS:
                swapped = journal.get(r.files.get(kind, ""))
                if swapped is not None and sha.get(kind) == swapped["old"]:
                    sha[kind] = swapped["new"]
            rows.append(FrameRecord(**{**r.to_json(), "sha256": sha}))
        if rows != records:
            write_manifest(manifest_path(root, split), rows)
            manifests[split] = rows
            changed = True
    linked = _link_choc_affordance(root, manifests)
    if linked and (root / HASH_LIST).is_file():  # the CHOC root's hash list names the new files too
        from chocaff.dataset.check import _read_hash_list  # the one reader of the list

        lines = {rel: digest for digest, rel in _read_hash_list(root)}
        lines.update(linked)
        atomic.write_text(root / HASH_LIST, "".join(f"{lines[p]}  {p}\n" for p in sorted(lines)))
    if changed or journal or linked:
        sha = {**card.get("sha256", {}), **{f"{s}/{MANIFEST_NAME}": sha256_file(manifest_path(root, s)) for s in splits}}
        if (root / HASH_LIST).is_file() and HASH_LIST in sha:
            sha[HASH_LIST] = sha256_file(root / HASH_LIST)
        card["sha256"] = sha
        card["class_images"] = "greyscale class ids (chocaff upgrade)"
        atomic.write_json(root / CARD_NAME, card)
    if journal_path.is_file():
        journal_path.unlink()
    return UpgradeReport(len(journal), already, len(linked))


def _link_choc_affordance(root: Path, manifests: dict[str, list[FrameRecord]]) -> dict[str, str]:
    """A new-data root (one with mixed-reality/annotations/) gets mixed-reality/affordance/<batch>/<index>.png.
    Returns path relative to root -> sha256 of each file added."""
    from chocaff.choc.layout import frame_path

    added: dict[str, str] = {}
    if not (root / "mixed-reality" / "annotations").is_dir():
        return added
    for records in manifests.values():
        for r in records:
            rel = r.files.get("affordance")
            if rel is None or not frame_path(root, "annotations", r.index).is_file():
                continue
            src = inside(root, rel, source=manifest_path(root, r.split), row=f"frame {r.index}, affordance")
            dst = frame_path(root, "affordance", r.index)
            data = src.read_bytes()
            if dst.is_file() and dst.read_bytes() == data:
                continue
            atomic.link_or_write(src, data, dst)
            added[dst.relative_to(root).as_posix()] = sha256_bytes(data)
    return added
