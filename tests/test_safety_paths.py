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
import json
import os
from chocaff.dataset.manifest import (
    read_dataset_card,
)
from chocaff.runner.driver import run_frames
from runner_jobs import NoiseJob, names
from cli_main import cli, one_line

TESTS = Path(__file__).resolve().parent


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


# --------------------------------------------------------------------------- paths stay inside their root


def _escaping_row(r: dict) -> dict:
    if r["index"] != "000001":
        return r
    return {**r, "files": {**r["files"], "rgb": "training/../../secret.png"}}


def test_manifest_row_leaving_the_dataset_is_refused_by_every_reader(tmp_path: Path) -> None:
    root = tmp_path / "box" / "ds"
    build_dataset(root)
    secret = tmp_path / "box" / "secret.png"
    shutil.copy(root / "training" / "rgb" / "000001.png", secret)
    tamper_rows(root, "training", _escaping_row)
    before = sorted(p.name for p in (tmp_path / "box").iterdir())

    res = cli(["split", str(root), "--protocol", "default"])
    assert res.exit_code == 1
    assert "manifest.jsonl" in res.output and "frame 000001, rgb" in res.output and "leaves the root" in res.output
    assert os.stat(secret).st_nlink == 1  # not hard-linked into the dataset
    res = cli(["crop", str(root), "--out", str(tmp_path / "crops"), "--size", "32", "--no-progress"])
    assert res.exit_code == 1 and "leaves the root" in res.output
    assert not list((tmp_path / "crops").rglob("*.png")) if (tmp_path / "crops").exists() else True
    res = cli(["check", str(root), "--no-progress"])
    assert res.exit_code == 1 and "leaves the root" in res.output
    assert sorted(p.name for p in (tmp_path / "box").iterdir()) == before


def test_symlinked_file_pointing_outside_is_not_read(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    build_dataset(root)
    outside = tmp_path / "outside.png"
    shutil.copy(root / "training" / "rgb" / "000001.png", outside)
    (root / "training" / "rgb" / "000001.png").unlink()
    (root / "training" / "rgb" / "000001.png").symlink_to(outside)
    from chocaff.dataset.reader import open_dataset

    ds = open_dataset(root)
    with pytest.raises(ChocaffError, match="resolves outside"):
        ds.read(ds.records("training")[0], "rgb")


def test_split_names_must_be_plain_folder_names(tmp_path: Path) -> None:
    from chocaff.dataset.protocol import read_protocol

    root = tmp_path / "ds"
    build_dataset(root)
    card = json.loads((root / "dataset.json").read_text())
    card["splits"].append("../../elsewhere")
    (root / "dataset.json").write_text(json.dumps(card))
    with pytest.raises(ChocaffError, match="not a plain folder name"):
        read_dataset_card(root)
    proto = tmp_path / "p.toml"
    proto.write_text('name = "x"\n[[split]]\nname = "../../evil"\nrole = "training"\nobjects = "all"\nbackgrounds = "all"\n')
    with pytest.raises(ChocaffError, match="not a plain folder name") as info:
        read_protocol(proto)
    assert str(proto) in one_line(info.value)

# --------------------------------------------------------------------------- no writes through linked folders


def test_symlinked_folder_inside_out_is_never_written_through(tmp_path: Path) -> None:
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    (out).mkdir()
    elsewhere.mkdir()
    (out / "training").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(ChocaffError, match="symbolic link") as info:
        run_frames(NoiseJob(str(out)), names(1, 5), out, workers=1, progress=False)
    assert str(out / "training") in one_line(info.value)
    assert list(elsewhere.iterdir()) == []
    # crop refuses the same planted link
    src = tmp_path / "ds"
    build_dataset(src)
    crops = tmp_path / "crops"
    crops.mkdir()
    (crops / "validation").symlink_to(elsewhere, target_is_directory=True)
    res = cli(["crop", str(src), "--out", str(crops), "--size", "32", "--no-progress"])
    assert res.exit_code == 1 and "symbolic link" in res.output
    assert list(elsewhere.iterdir()) == []
