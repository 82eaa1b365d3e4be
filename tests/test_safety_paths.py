"""Files outside a dataset stay harmless: every path read from a dataset, a manifest or a cache resolves inside
its root, and no command writes through a symbolic link it did not make (README "Safety").

Each test plants the attack itself (rows re-signed so only their content gives them away, links where chocaff
will write) and checks the one-line refusal and that the file or folder outside was neither read into the
output nor written."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

import chocaff.core.images as images
from _dataset_factory import build_dataset, tamper_rows
from chocaff.core.errors import ChocaffError
from cli_main import run_main, tree_state
from test_upgrade import _old_palette_png


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _copies_of(data: bytes, folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.is_file() and p.read_bytes() == data] if folder.exists() else []


# --------------------------------------------------------------------------- upgrade


def test_upgrade_refuses_a_row_naming_a_file_outside_the_dataset(tmp_path, monkeypatch, capsys):
    root = tmp_path / "box" / "ds"
    with monkeypatch.context() as m:
        m.setattr(images, "encode_label_png", _old_palette_png)
        build_dataset(root)
    victim = tmp_path / "victim.png"  # a palette PNG the upgrade would rewrite: root/../../victim.png
    shutil.copy(root / "training" / "label" / "000001.png", victim)
    before = victim.read_bytes()

    def escape(r: dict) -> dict:
        if r["index"] != "000001":
            return r
        return {**r, "files": {**r["files"], "label": "../../victim.png"}, "sha256": {**r["sha256"], "label": _sha(victim)}}

    tamper_rows(root, "training", escape)
    state = tree_state(root)
    code, err = run_main(["upgrade", root], capsys)
    assert code == 1 and "leaves the root" in err and "frame 000001, label" in err
    assert victim.read_bytes() == before
    assert not list(tmp_path.glob(".victim*"))  # no upgraded copy planted beside it either
    assert tree_state(root) == state  # refused before anything was written


def test_upgrade_refuses_journal_entries_outside_the_dataset(tmp_path, monkeypatch):
    from chocaff.core.atomic import write_json
    from chocaff.dataset.upgrade import JOURNAL, upgrade_dataset

    root = tmp_path / "box" / "ds"
    with monkeypatch.context() as m:
        m.setattr(images, "encode_label_png", _old_palette_png)
        build_dataset(root)
    victim = tmp_path / "box" / "victim.png"
    victim.write_bytes(b"mine")
    (tmp_path / "box" / ".victim.upgrade.png").write_bytes(b"planted")
    write_json(root / JOURNAL, {"files": {"../victim.png": {"old": _sha(victim), "new": hashlib.sha256(b"planted").hexdigest()}}})
    with pytest.raises(ChocaffError, match="leaves the root"):
        upgrade_dataset(root)
    assert victim.read_bytes() == b"mine"


# --------------------------------------------------------------------------- export


def _escaping_rgb(outside: Path, how: str):
    def change(r: dict) -> dict:
        if r["index"] != "000003":
            return r
        rel = str(outside) if how == "absolute" else "validation/../../outside.png"
        return {**r, "files": {**r["files"], "rgb": rel}, "sha256": {**r["sha256"], "rgb": _sha(outside)}}
    return change


@pytest.mark.parametrize("how", ["absolute", "dotdot"])
@pytest.mark.parametrize("fmt", [["-f", "bop"], ["-f", "coco", "-m", "instance"], ["-f", "coco"]])
def test_export_refuses_rows_naming_files_outside_the_dataset(tmp_path, capsys, how, fmt):
    root = tmp_path / "box" / "ds"
    build_dataset(root)
    outside = tmp_path / "box" / "outside.png"  # = root/validation/../../outside.png
    outside.write_bytes(b"\x89PNG private photo" + bytes(200))
    tamper_rows(root, "validation", _escaping_rgb(outside, how))
    out = tmp_path / ("bop" if "bop" in fmt else "coco.json")
    code, err = run_main(["export", root, *fmt, "-o", out, "--no-progress"], capsys)
    assert code == 1 and "leaves the root" in err and "frame 000003, rgb" in err
    assert not out.exists() or (out.is_dir() and not _copies_of(outside.read_bytes(), out))


def test_bop_export_never_writes_through_a_link_planted_in_its_output(tmp_path, capsys):
    root = tmp_path / "ds"
    build_dataset(root)
    out, elsewhere = tmp_path / "bop", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    (out / "models").symlink_to(elsewhere, target_is_directory=True)
    code, err = run_main(["export", root, "-f", "bop", "-o", out, "--no-progress"], capsys)
    assert code == 1 and "symbolic link" in err and str(out / "models") in err
    assert list(elsewhere.iterdir()) == []


def test_coco_export_refuses_an_rgb_linked_outside_the_dataset(tmp_path, capsys):
    """A row may name a file inside the dataset that is a link to one outside: `file_name` must not lead there."""
    root = tmp_path / "ds"
    build_dataset(root)
    outside = tmp_path / "outside.png"
    rgb = root / "validation" / "rgb" / "000003.png"
    shutil.copy(rgb, outside)
    rgb.unlink()
    rgb.symlink_to(outside)
    code, err = run_main(["export", root, "-f", "coco", "-m", "instance", "-o", tmp_path / "c.json", "--no-progress"],
                         capsys)
    assert code == 1 and "resolves outside" in err
    assert not (tmp_path / "c.json").exists()


# --------------------------------------------------------------------------- the grasp cache beside a user's container


def _own_container(folder: Path, object_id: int = 60) -> Path:
    """A labelled container with an id the bundled grasp table does not cover (its grasps are fitted)."""
    from chocaff.mesh.labelled import LabelledMesh
    from chocaff.mesh.library import generate
    from chocaff.mesh.usd_io import write_labelled_usd

    g = generate(1)
    folder.mkdir(parents=True, exist_ok=True)
    usd = folder / "mycup.usdc"
    write_labelled_usd(usd, LabelledMesh(g.mesh, g.truth_labels, g.spec.category, object_id, "mycup", {}),
                       source_name="test", source_sha256="0" * 64, method={"kind": "construction"})
    return usd


@pytest.mark.parametrize("level", ["cache", "version"])
def test_grasp_cache_is_never_read_or_written_through_a_planted_link(tmp_path, level, monkeypatch):
    import chocaff.hands.build as build
    from chocaff.hands.own import CACHE_SUFFIX, cache_folder, own_grasps

    usd = _own_container(tmp_path / "objs")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    folder = cache_folder(usd)
    if level == "cache":  # objs/mycup.grasps -> elsewhere
        (usd.parent / f"{usd.stem}{CACHE_SUFFIX}").symlink_to(elsewhere, target_is_directory=True)
    else:  # objs/mycup.grasps/<hand>-<digest> -> elsewhere, holding a planted "cached" table
        folder.parent.mkdir(parents=True)
        folder.symlink_to(elsewhere, target_is_directory=True)
        (elsewhere / "grasp_datastructure.json").write_text('{"grasps": []}')
    before = sorted(p.name for p in elsewhere.iterdir())
    monkeypatch.setattr(build, "grasp_rows", lambda *a, **k: pytest.fail("grasps were fitted for a linked cache"))
    with pytest.raises(ChocaffError, match="symbolic link"):
        own_grasps(usd, 60)
    assert sorted(p.name for p in elsewhere.iterdir()) == before


# --------------------------------------------------------------------------- the library index of build-library


def test_build_library_never_deletes_a_file_its_index_names_outside_the_folder(tmp_path, capsys):
    """A rebuilt container replaces the file its index row names, and that old file is removed: the row's
    path is read from a file in the folder, so it must lie in the folder."""
    out = tmp_path / "lib"
    out.mkdir()
    victim = tmp_path / "victim.usdc"
    victim.write_bytes(b"someone's work")
    (out / "object_datastructure.json").write_text(
        '{"objects": [{"id": 29, "file": "../victim.usdc", "name": "x"}]}')
    code, err = run_main(["build-library", "--out", out, "--ids", "29"], capsys)
    assert code == 1 and "leaves the root" in err and "object 29" in err
    assert victim.read_bytes() == b"someone's work"
    assert sorted(p.name for p in out.iterdir()) == ["object_datastructure.json"]  # refused before building
