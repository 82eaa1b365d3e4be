"""`chocaff split`: re-splitting a dataset moves frames, rewrites manifests and card, keeps files intact."""

from __future__ import annotations

from typer.testing import CliRunner

from _dataset_factory import TWO_SPLITS, build_dataset
from chocaff.cli import app
from chocaff.dataset.reader import open_dataset
from chocaff.core.images import sha256_file


def _run(*args):
    return CliRunner().invoke(app, list(map(str, args)))


def test_resplit_with_another_protocol(tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    root = tmp_path / "ds"
    build_dataset(root)
    (root / "report.json").write_text("{}\n")
    proto = tmp_path / "two.toml"
    proto.write_text(TWO_SPLITS)
    res = _run("split", root, "--protocol", proto)
    assert res.exit_code == 0, res.output
    assert "heldout" in res.output
    ds = open_dataset(root)
    assert ds.splits == ("train", "heldout")
    assert [r.index for r in ds.records("train")] == ["000001", "000002", "000005"]
    assert [(r.index, r.object_id) for r in ds.records("heldout")] == [("000003", 4), ("000006", 10)]
    assert ds.card["counts"] == {"train": 3, "heldout": 2, "total": 5}
    assert ds.card["dropped"]["count"] == 1 and ds.card["previous_protocol"] == "choc_aff"
    assert ds.card["config"] == {"renderer": "test", "size": [64, 48]} and ds.card["seed"] == 7
    for r in ds.all_records():
        for kind, rel in r.files.items():
            assert rel.startswith(r.split + "/")
            assert sha256_file(root / rel) == r.sha256[kind]
    assert not (root / "training").exists() and not (root / "validation").exists()
    assert (root / "dropped" / "manifest.jsonl").is_file() and (root / "dropped" / "rgb" / "000004.png").is_file()
    assert (root / "report.json").is_file()
    # (.chocaff-journal/ holds the output-folder lock every in-place command takes: chocaff.core.folder_lock)
    assert sorted(p.name for p in root.iterdir() if p.name != ".chocaff-journal") == [
        "README.md", "dataset.json", "dropped", "heldout", "report.json", "train"]

    # and back to CHOC-AFF: the dropped frame returns, the layout equals a fresh build byte for byte
    res = _run("split", root, "--protocol", "choc_aff")
    assert res.exit_code == 0, res.output
    fresh = tmp_path / "fresh"
    build_dataset(fresh)
    assert (root / "dataset.json").read_text().replace('"previous_protocol": "two",\n  ', "") == (fresh / "dataset.json").read_text()
    for s in ("training", "validation", "test_background", "test_instances"):
        assert (root / s / "manifest.jsonl").read_bytes() == (fresh / s / "manifest.jsonl").read_bytes()
    assert not (root / "dropped").exists()


def test_resplit_refuses_a_protocol_violating_holdouts(tmp_path):
    root = tmp_path / "ds"
    build_dataset(root)
    before = (root / "dataset.json").read_bytes()
    proto = tmp_path / "bad.toml"
    # only ids named: loads fine, but this dataset has object 29 in no split
    proto.write_text('[[split]]\nname = "training"\nobjects = [0, 4, 33, 10]\nbackgrounds = "all"\n')
    res = _run("split", root, "--protocol", proto)
    assert res.exit_code != 0
    assert "bad.toml" in str(res.exception) and "object 29" in str(res.exception)
    assert (root / "dataset.json").read_bytes() == before and (root / "training" / "rgb" / "000001.png").is_file()


def test_resplit_keeps_symlinked_frames_as_links(tmp_path):
    import os

    root = tmp_path / "ds"
    build_dataset(root)
    # frame 000001's rgb as a relative link to a file outside the split folders (render --choc --files link)
    src = root / "training" / "rgb" / "000001.png"
    (root / "source").mkdir()
    os.replace(src, root / "source" / "000001.png")
    os.symlink("../../source/000001.png", src)
    proto = tmp_path / "all.toml"
    proto.write_text('[[split]]\nname = "everything"\nrole = "training"\nobjects = "all"\nbackgrounds = "all"\n')
    res = _run("split", root, "--protocol", proto)
    assert res.exit_code == 0, res.output
    moved = root / "everything" / "rgb" / "000001.png"
    assert moved.is_symlink() and os.readlink(moved) == "../../source/000001.png"
    from chocaff.dataset.check import check_dataset

    assert check_dataset(root).ok
