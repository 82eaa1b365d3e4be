"""Untrusted run folders stay harmless, unfinished datasets never pass `check`, one line for every bad input
(issue 14). Each test plants the attack or the fault itself and checks the one-line refusal and that
nothing was read or written where it must not be."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from _dataset_factory import build_dataset
from chocaff.cli import app
from chocaff.core.errors import USER_ERRORS, ChocaffError
from chocaff.dataset.manifest import (
    HASH_LIST,
    RUN_STATE,
    FrameRecord,
    read_dataset_card,
    read_manifest,
    write_dataset_card,
    write_manifest,
    write_split_manifests,
)
from chocaff.runner.driver import run_frames
from chocaff.runner.journal import JOURNAL_DIR, iter_journal
from chocaff.runner.records import FrameOutcome
from runner_jobs import NoiseJob, names, tree_hashes

PHOTOS = Path(__file__).parent / "data" / "backgrounds"  # test photos with their own tables (not the default set)

TESTS = Path(__file__).resolve().parent


class _Result:
    def __init__(self, exit_code: int, output: str) -> None:
        self.exit_code, self.output = exit_code, output


def _cli(args: list[str]) -> _Result:
    """Run the CLI as `chocaff.cli.main` does: a user error is one line and exit 1; anything else fails the test."""
    res = CliRunner().invoke(app, args)
    exc = res.exception
    if exc is None or isinstance(exc, SystemExit):
        return _Result(res.exit_code, res.output)
    if isinstance(exc, USER_ERRORS):
        return _Result(1, res.output + f"error: {exc}\n")
    raise exc  # a traceback: the test fails with it


def _one_line(exc: ChocaffError) -> str:
    text = str(exc)
    assert "\n" not in text and "Traceback" not in text
    return text


# --------------------------------------------------------------------------- 1. checkpoints run no code


@pytest.mark.train
def test_crafted_checkpoint_is_refused_and_its_payload_never_runs(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    from chocaff.acanet.trainer import read_checkpoint, write_checkpoint

    marker = tmp_path / "PWNED"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    evil = tmp_path / "best.pt"
    torch.save({"model": {}, "config": {"model": "acanet"}, "x": Payload()}, evil)
    with pytest.raises(ChocaffError, match="refused") as info:
        read_checkpoint(evil)
    assert str(evil) in _one_line(info.value)
    assert not marker.exists()
    # the run-folder commands go through the same reader
    (tmp_path / "run").mkdir()
    shutil.copy(evil, tmp_path / "run" / "best.pt")
    photo = tmp_path / "p.png"
    from chocaff.core.images import write_png

    write_png(photo, np.zeros((32, 32, 3), np.uint8))
    res = _cli(["predict", str(tmp_path / "run"), str(photo), "-o", str(tmp_path / "pred")])
    assert res.exit_code == 1 and not marker.exists()

    # what the trainer really writes loads with weights_only=True
    net = torch.nn.Linear(3, 2)
    opt = torch.optim.SGD(net.parameters(), lr=0.1, momentum=0.9)
    net(torch.ones(1, 3)).sum().backward()
    opt.step()
    real = {"version": 1, "config": {"model": "acanet", "lr": 0.01, "out": "runs/x"}, "model": net.state_dict(),
            "optimizer": opt.state_dict(), "classes": ["background", "graspable"], "val_miou": None,
            "state": {"epoch": 1, "step": 3, "best_miou": float("-inf"), "log": [{"epoch": 1, "val_iou": {"arm": None}}]}}
    write_checkpoint(tmp_path / "last.pt", real)
    back = read_checkpoint(tmp_path / "last.pt")
    assert back["state"]["log"] == real["state"]["log"] and torch.equal(back["model"]["weight"], net.weight)


# --------------------------------------------------------------------------- 2. paths stay inside their root


def _rewrite_rows(root: Path, split: str, change) -> None:
    """Edit manifest rows and re-sign them (new manifest sha in the card), as an attacker would."""
    rows = read_manifest(root / split / "manifest.jsonl")
    rows = [change(r) for r in rows]
    write_manifest(root / split / "manifest.jsonl", rows)
    card = read_dataset_card(root)
    from chocaff.dataset.protocol import read_protocol

    all_rows = [r for s in card["splits"] for r in read_manifest(root / s / "manifest.jsonl")]
    write_dataset_card(root, protocol=read_protocol("choc_aff"), records=all_rows, config=card["config"], seed=card["seed"])


def _escaping_row(r: FrameRecord) -> FrameRecord:
    import dataclasses

    if r.index != "000001":
        return r
    return dataclasses.replace(r, files={**r.files, "rgb": "training/../../secret.png"})


def test_manifest_row_leaving_the_dataset_is_refused_by_every_reader(tmp_path: Path) -> None:
    root = tmp_path / "box" / "ds"
    build_dataset(root)
    secret = tmp_path / "box" / "secret.png"
    shutil.copy(root / "training" / "rgb" / "000001.png", secret)
    _rewrite_rows(root, "training", _escaping_row)
    before = sorted(p.name for p in (tmp_path / "box").iterdir())

    res = _cli(["split", str(root), "--protocol", "default"])
    assert res.exit_code == 1
    assert "manifest.jsonl" in res.output and "frame 000001, rgb" in res.output and "leaves the root" in res.output
    assert os.stat(secret).st_nlink == 1  # not hard-linked into the dataset
    res = _cli(["crop", str(root), "--out", str(tmp_path / "crops"), "--size", "32", "--no-progress"])
    assert res.exit_code == 1 and "leaves the root" in res.output
    assert not list((tmp_path / "crops").rglob("*.png")) if (tmp_path / "crops").exists() else True
    res = _cli(["check", str(root), "--no-progress"])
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
    assert str(proto) in _one_line(info.value)


# --------------------------------------------------------------------------- 3. no writes through linked folders


def test_symlinked_folder_inside_out_is_never_written_through(tmp_path: Path) -> None:
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    (out).mkdir()
    elsewhere.mkdir()
    (out / "training").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(ChocaffError, match="symbolic link") as info:
        run_frames(NoiseJob(str(out)), names(1, 5), out, workers=1, progress=False)
    assert str(out / "training") in _one_line(info.value)
    assert list(elsewhere.iterdir()) == []
    # crop refuses the same planted link
    src = tmp_path / "ds"
    build_dataset(src)
    crops = tmp_path / "crops"
    crops.mkdir()
    (crops / "validation").symlink_to(elsewhere, target_is_directory=True)
    res = _cli(["crop", str(src), "--out", str(crops), "--size", "32", "--no-progress"])
    assert res.exit_code == 1 and "symbolic link" in res.output
    assert list(elsewhere.iterdir()) == []


# --------------------------------------------------------------------------- 4. decompression bombs


def _png_claiming(w: int, h: int) -> bytes:
    """A small, well-formed PNG header claiming w x h RGB pixels (its data is a few KB of zeros)."""
    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 400_000, 9)) + chunk(b"IEND", b"")


@pytest.mark.parametrize("side", [11000, 20000])
def test_bomb_png_is_refused_before_decoding(tmp_path: Path, side: int) -> None:
    from chocaff.core.images import MAX_IMAGE_PIXELS, read_image
    from chocaff.scene.backgrounds import read_backgrounds

    assert side * side > MAX_IMAGE_PIXELS
    bg = tmp_path / "bgs"
    bg.mkdir()
    bomb = bg / "000000.png"
    bomb.write_bytes(_png_claiming(side, side))
    assert bomb.stat().st_size < 10_000
    for call in (lambda: read_image(bomb), lambda: read_image(bomb, mode="label"), lambda: read_backgrounds(bg)):
        with pytest.raises(ChocaffError, match=f"claims {side}x{side} pixels") as info:
            call()
        assert str(bomb) in _one_line(info.value)


# --------------------------------------------------------------------------- 5. unfinished runs are reported


RUN_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from runner_jobs import NoiseJob, names
from chocaff.dataset.manifest import write_dataset_card, write_split_manifests
from chocaff.runner.driver import run_frames

if __name__ == "__main__":
    out = sys.argv[1]
    res = run_frames(NoiseJob(out, sleep=float(sys.argv[2])), names(1, 40), out, workers=2, progress=False)
    write_split_manifests(out, res.records, splits=["training"])
    write_dataset_card(out, protocol=None, records=res.records, config={{}}, seed=7, splits=["training"])
    sys.exit(res.exit_code)
"""


def _incomplete_errors(root: Path) -> list[str]:
    from chocaff.dataset.check import check_dataset

    return [e.problem for e in check_dataset(root).errors if "incomplete" in e.problem or "failed" in e.problem]


def test_sigterm_mid_run_leaves_a_dataset_that_check_and_the_loader_call_incomplete(tmp_path: Path) -> None:
    from chocaff.dataset.reader import open_dataset

    out = tmp_path / "out"
    script = tmp_path / "run.py"
    script.write_text(RUN_SCRIPT.format(tests=str(TESTS)))
    proc = subprocess.Popen([sys.executable, str(script), str(out), "0.05"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while sum(1 for r in iter_journal(out) if r.get("kind") == "record") < 8:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run did not start"
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 143, stderr
    card = read_dataset_card(out)
    done = card["completion"]
    assert done["state"] == "interrupted" and done["expected"] == 40 and 8 <= done["written"] < 40
    assert done["pending"] == 40 - done["written"] and not done["complete"]
    problems = _incomplete_errors(out)
    assert len(problems) == 1 and f"40 frames expected, {done['written']} present" in problems[0]
    assert "run the same command again" in problems[0]
    with pytest.raises(ChocaffError, match="incomplete"):
        open_dataset(out)

    # the same command again finishes it; then nothing is reported
    subprocess.run([sys.executable, str(script), str(out), "0"], check=True, timeout=120)
    assert read_dataset_card(out)["completion"]["state"] == "finished"
    assert _incomplete_errors(out) == []
    open_dataset(out)


def test_killed_run_is_incomplete_even_with_an_old_card(tmp_path: Path) -> None:
    """kill -9 after a finished run was resumed with more frames: the old card still looks complete."""
    from chocaff.dataset.manifest import write_run_state

    out = tmp_path / "out"
    res = run_frames(NoiseJob(str(out)), names(1, 6), out, workers=1, progress=False)
    write_split_manifests(out, res.records, splits=["training"])
    write_dataset_card(out, protocol=None, records=res.records, config={}, seed=7, splits=["training"])
    assert _incomplete_errors(out) == []
    write_run_state(out, {"state": "running", "expected": 12})  # what a second run leaves when killed
    problems = _incomplete_errors(out)
    assert len(problems) == 1 and "still running or was killed" in problems[0] and "12 frames expected" in problems[0]


def test_a_run_whose_every_frame_failed_does_not_pass_check(tmp_path: Path) -> None:
    out = tmp_path / "out"
    frames = names(1, 4)
    res = run_frames(NoiseJob(str(out), fail=tuple(frames)), frames, out, workers=1, progress=False)
    write_split_manifests(out, res.records, splits=["training"])
    card = write_dataset_card(out, protocol=None, records=res.records, config={}, seed=7, splits=["training"])
    assert card["completion"]["failed"] == 4 and len(card["completion"]["failures"]) == 4
    assert card["completion"]["failures"][0]["reason"] == "malformed annotation (test)"
    res = _cli(["check", str(out), "--no-progress"])
    assert res.exit_code == 1 and "4 of 4 frames failed" in res.output


# --------------------------------------------------------------------------- 7. disk full


class FullDiskJob(NoiseJob):
    """NoiseJob on a disk that is full while `full_flag` exists: frames from `full_from` on cannot be written."""

    def __init__(self, out: str, full_flag: str, full_from: int) -> None:
        super().__init__(out)
        self.full_flag, self.full_from = full_flag, full_from

    def process(self, index: str) -> FrameOutcome:
        if int(index) >= self.full_from and os.path.exists(self.full_flag):
            raise OSError(errno.ENOSPC, "No space left on device", str(Path(self.out) / "training" / "rgb" / f"{index}.png"))
        return super().process(index)


def _reference(tmp_path: Path, frames) -> dict[str, str]:
    ref = tmp_path / "reference"
    run_frames(NoiseJob(str(ref)), frames, ref, workers=1, progress=False)
    return tree_hashes(ref)


def test_disk_full_stops_at_once_with_one_line_and_resume_finishes(tmp_path: Path) -> None:
    frames = names(1, 20)
    out, flag = tmp_path / "out", tmp_path / "disk-is-full"
    flag.touch()
    job = FullDiskJob(str(out), str(flag), full_from=9)
    with pytest.raises(ChocaffError, match="disk full") as info:
        run_frames(job, frames, out, workers=1, progress=False)
    line = _one_line(info.value)
    assert "stopped after 8 of 20 frames" in line and "12 frames left" in line and "run the same command again" in line
    assert json.loads((out / RUN_STATE).read_text())["state"] == "disk full"
    assert [r["frame"] for r in iter_journal(out) if r.get("kind") == "record"] == frames[:8]  # stopped at the first
    flag.unlink()  # space freed
    res = run_frames(job, frames, out, workers=1, progress=False)
    assert res.skipped == 8 and not res.failures and not res.pending
    assert tree_hashes(out) == {k: v for k, v in _reference(tmp_path, frames).items()}


def _mount_tmpfs(path: Path, size: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                          capture_output=True).returncode == 0


def test_disk_full_on_a_real_small_file_system(tmp_path: Path) -> None:
    """A 256 KiB tmpfs fills up mid-run (real ENOSPC in worker processes); after growing it, resume finishes."""
    mnt = tmp_path / "small"
    if not _mount_tmpfs(mnt, "256k"):
        pytest.skip("cannot mount a small tmpfs here (needs root); test_disk_full_stops_at_once... simulates it")
    try:
        frames = names(1, 60)  # about 14 KB per frame: ~0.8 MB in all
        out = mnt / "out"
        with pytest.raises(ChocaffError, match="disk full") as info:
            run_frames(NoiseJob(str(out)), frames, out, workers=2, progress=False)
        line = _one_line(info.value)
        assert "MB more needed" in line and "run the same command again" in line
        assert not [p for p in out.rglob("*.tmp*") if JOURNAL_DIR not in p.parts]  # nothing half-written
        subprocess.run(["mount", "-o", "remount,size=8m", str(mnt)], check=True)
        res = run_frames(NoiseJob(str(out)), frames, out, workers=2, progress=False)
        assert res.skipped > 0 and not res.failures and not res.pending
        assert tree_hashes(out) == _reference(tmp_path, frames)
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


# --------------------------------------------------------------------------- 8, 9. one clear line


def test_unusable_output_paths_are_refused_up_front(tmp_path: Path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    src = tmp_path / "ds"
    build_dataset(src)
    for args, fragment in (
        (["render", "--out", str(afile), "--limit", "1"], "is a file, not a folder"),
        (["render", "--out", str(afile / "sub"), "--limit", "1"], "lies under"),
        (["crop", str(src), "--out", str(afile / "c"), "--no-progress"], "lies under"),
        (["check", str(src), "--json", str(afile / "r.json"), "--no-progress"], "lies under"),
        (["preview", str(src), "-o", str(tmp_path)], "is a folder"),
        (["render", "--limit", "0", "--out", str(tmp_path / "o")], "--limit must be at least 1"),
    ):
        res = _cli(args)
        assert res.exit_code == 1 and fragment in res.output, (args, res.output)
        assert "Traceback" not in res.output
    assert not (tmp_path / "o").exists()


def test_read_only_output_folder_is_refused_up_front(tmp_path: Path) -> None:
    from chocaff.core.paths import check_output_dir

    ro = tmp_path / "ro"
    if os.geteuid() == 0:
        if not _mount_tmpfs(ro, "64k") or subprocess.run(["mount", "-o", "remount,ro", str(ro)]).returncode:
            pytest.skip("cannot make a read-only mount here")
    else:
        ro.mkdir()
        ro.chmod(0o500)
    try:
        with pytest.raises(ChocaffError, match="cannot write in") as info:
            check_output_dir(ro / "out")
        assert str(ro / "out") in _one_line(info.value)
    finally:
        if os.geteuid() == 0:
            subprocess.run(["umount", "-l", str(ro)], capture_output=True)
        else:
            ro.chmod(0o700)


@pytest.mark.train
def test_bad_torch_options_are_one_line(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    src = tmp_path / "ds"
    build_dataset(src)
    res = _cli(["train", str(src), "--out", str(tmp_path / "run"), "--max-steps", "-1", "--no-progress"])
    assert res.exit_code == 1 and "--max-steps must be 0 or more" in res.output
    assert not (tmp_path / "run").exists()
    from chocaff.acanet.trainer import resolve_device

    with pytest.raises(ChocaffError, match="--device must be auto, cpu, cuda or cuda:N, got 'tpu'"):
        resolve_device("tpu")


def test_label_mesh_on_a_directory_says_so(tmp_path: Path) -> None:
    res = _cli(["label-mesh", str(tmp_path), "-c", "nonstem", "-o", str(tmp_path / "x.usdc")])
    assert res.exit_code == 1 and "is a directory" in res.output


def test_wrong_size_choc_mask_is_blamed_on_the_mask(tmp_path: Path) -> None:
    """One frame: the camera comes from the photo, so the (wrong) mask is the file named."""
    from chocaff.choc.layout import frame_path
    from chocaff.core.images import write_png
    from chocaff.render.choc import probe_intrinsics

    write_png(frame_path(tmp_path, "rgb", 1), np.zeros((120, 160, 3), np.uint8))
    write_png(frame_path(tmp_path, "mask", 1), np.zeros((60, 80), np.uint8))
    cam = probe_intrinsics(tmp_path, [1])
    assert (cam.width, cam.height) == (160, 120)


def test_usd_wrapper_records_every_composed_file(tmp_path: Path) -> None:
    from pxr import Usd, UsdGeom

    from chocaff.commands.label_mesh import label_one
    from chocaff.core.images import sha256_file
    from chocaff.mesh.library import generate

    g = generate(29)
    inner = tmp_path / "geometry" / "cup.usda"
    inner.parent.mkdir()
    stage = Usd.Stage.CreateNew(str(inner))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    m = UsdGeom.Mesh.Define(stage, "/cup")
    m.CreatePointsAttr([tuple(map(float, v)) for v in g.mesh.vertices])
    m.CreateFaceVertexCountsAttr([3] * len(g.mesh.faces))
    m.CreateFaceVertexIndicesAttr([int(i) for i in g.mesh.faces.ravel()])
    stage.SetDefaultPrim(m.GetPrim())
    stage.GetRootLayer().Save()
    wrapper = tmp_path / "wrapper.usda"
    w = Usd.Stage.CreateNew(str(wrapper))
    UsdGeom.SetStageUpAxis(w, UsdGeom.Tokens.z)
    w.DefinePrim("/obj").GetReferences().AddReference("geometry/cup.usda")
    w.GetRootLayer().Save()
    lm, _, loaded = label_one(wrapper, category="nonstem", object_id=None, up="z", unit="m", overrides_path=None)
    assert loaded.sha256 == sha256_file(wrapper)
    assert lm.meta["source_composed_sha256"] == {"geometry/cup.usda": sha256_file(inner)}


# --------------------------------------------------------------------------- 10. scans at real sizes


def _binary_ply(path: Path, n_faces: int) -> None:
    """A flat strip of n_faces triangles as binary PLY (written directly: fast at any size)."""
    n = n_faces // 2 + 1
    xs = np.arange(n, dtype=np.float32) * 1e-4
    verts = np.zeros((2 * n, 3), np.float32)
    verts[0::2, 0] = xs
    verts[1::2, 0] = xs
    verts[1::2, 1] = 1e-3
    i = np.arange(n_faces)
    a = i + (i % 2) * 0
    faces = np.stack([a, a + 1, a + 2], axis=1).astype(np.int32)
    rec = np.zeros(n_faces, dtype=[("n", "u1"), ("f", "<i4", (3,))])
    rec["n"], rec["f"] = 3, faces
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(verts)}\nproperty float x\nproperty float y\n"
              f"property float z\nelement face {n_faces}\nproperty list uchar int vertex_indices\nend_header\n")
    path.write_bytes(header.encode() + verts.astype("<f4").tobytes() + rec.tobytes())


def test_oversized_scan_is_refused_from_its_header_before_loading(tmp_path: Path, monkeypatch) -> None:
    import chocaff.mesh.meshio as meshio
    from chocaff.commands.label_mesh import label_one
    from chocaff.mesh.labeller import MAX_FACES

    big = tmp_path / "scan.ply"
    _binary_ply(big, MAX_FACES + 2)
    monkeypatch.setattr(meshio, "read_mesh", lambda *a, **k: pytest.fail("the oversized mesh was loaded"))
    with pytest.raises(ChocaffError, match="above the labeller's limit") as info:
        label_one(big, category="nonstem", object_id=None, up="z", unit="m", overrides_path=None)
    assert f"{MAX_FACES + 2:,} faces" in _one_line(info.value) and "decimate" in str(info.value)


@pytest.mark.parametrize("fmt", ["ply", "stl", "obj", "off", "glb"])
def test_quick_face_count_matches_trimesh(tmp_path: Path, fmt: str) -> None:
    import trimesh

    from chocaff.mesh.meshio import quick_face_count

    mesh = trimesh.creation.icosphere(subdivisions=3)
    path = tmp_path / f"m.{fmt}"
    mesh.export(path)
    assert quick_face_count(path) == len(trimesh.load(path, force="mesh", process=False).faces) == len(mesh.faces)
    if fmt == "stl":
        (tmp_path / "a.stl").write_bytes(trimesh.exchange.stl.export_stl_ascii(mesh).encode())
        assert quick_face_count(tmp_path / "a.stl") == len(mesh.faces)


# --------------------------------------------------------------------------- 6. check covers mixed-reality/


def test_check_verifies_the_choc_root_and_reports_extra_files(tmp_path: Path) -> None:
    from chocaff.dataset.check import check_dataset
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.new import run_new_full
    from test_render_new import build_assets

    lib, gdir = build_assets(tmp_path / "assets")
    out = tmp_path / "out"
    cfg = RenderConfig(seed=5, frames_per_pair=1, objects=lib, grasps=gdir, limit=2,
                       backgrounds=PHOTOS, background_names=("000000.png", "000001.png"))
    run_new_full(cfg, RunOptions(out=out, workers=1, progress=False, contact_sheet=False))
    listed = (out / HASH_LIST).read_text().splitlines()
    assert any("/annotations/" in ln for ln in listed) and any("extra/grasps/" in ln for ln in listed)
    assert check_dataset(out).ok, check_dataset(out).errors
    mr = out / "mixed-reality"
    ann = sorted(mr.rglob("annotations/*/*.json"))
    depth = sorted(mr.rglob("depth/*/*.png"))
    ann[0].unlink()
    ann[1].write_text(ann[1].read_text().replace("background_id", "background_id "))
    depth[0].write_bytes(depth[0].read_bytes()[:100])
    stray = mr / "rgb" / "stray.png"
    stray.write_bytes(b"x")
    errors = {(e.path, e.problem.split(" (")[0]) for e in check_dataset(out).errors}
    assert (str(ann[0]), "file missing") in errors
    assert (str(ann[1]), "sha256 differs from files.sha256") in errors
    assert (str(depth[0]), "sha256 differs from files.sha256") in errors
    assert (str(stray), "extra file: no manifest row or hash list names it") in errors
    # and a resumed render of the same command puts the root back
    run_new_full(cfg, RunOptions(out=out, workers=1, progress=False, contact_sheet=False))
    stray.unlink()
    assert check_dataset(out).ok
