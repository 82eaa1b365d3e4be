"""The installed package: its command line, and that it works outside the clone with its bundled data.

`.ci/run` installs chocaff from a wheel (not editable) and runs pytest from `tests/`
(no `__init__.py`, so the installed package is imported): these tests then prove the
wheel carries `cad_labels/`, `backgrounds/` and `manifests/`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import chocaff
from chocaff.core import assets
from chocaff.cli import COMMAND_MODULES

REPO = Path(__file__).resolve().parents[1]


def _chocaff(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("CHOCAFF_DATA", "PYTHONPATH")}
    return subprocess.run(
        [sys.executable, "-m", "chocaff", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600
    )


def test_version_and_help_of_every_subcommand(tmp_path):
    out = _chocaff("--version", cwd=tmp_path)
    assert out.returncode == 0 and out.stdout.strip() == f"chocaff {chocaff.__version__}"
    top = _chocaff("--help", cwd=tmp_path)
    assert top.returncode == 0
    names = [m.replace("_", "-") for m in COMMAND_MODULES]
    names = ["build-library" if n == "library" else "build-grasps" if n == "grasps" else n for n in names]
    for name in names:
        assert name in top.stdout, f"{name} missing from chocaff --help"
        sub = _chocaff(name, "--help", cwd=tmp_path)
        assert sub.returncode == 0, sub.stderr
        assert "Usage: chocaff " + name in " ".join(sub.stdout.split())


def test_bundled_data_is_complete():
    lib = assets.cad_labels_dir()
    from chocaff.hands.grasps import read_grasp_table
    from chocaff.mesh.real_models import MODELS

    assert len(sorted(lib.glob("*.usdc"))) == 48 + len(MODELS)
    assert (lib / "object_datastructure.json").is_file() and (lib / "ATTRIBUTION.md").is_file()
    for model in MODELS:  # each real model's texture maps travel with it
        from chocaff.mesh.usd_io import read_usd_info

        for rec in (read_usd_info(lib / f"{model.object_id:04d}_{model.name}.usdc")["material"].get("textures") or {}).values():
            assert (lib / rec["file"]).is_file()
    assert len(sorted((lib / "grasps" / "meshes").glob("*.glb"))) == len(read_grasp_table()) >= 288
    assert len(sorted(assets.backgrounds_dir().glob("*.jpg"))) == 39
    assert {p.name for p in assets.manifests_dir().glob("*.toml")} >= {"choc_aff.toml", "default.toml"}


def test_wheel_install_carries_its_data():
    """Where chocaff runs from an installed wheel, the data must come from inside the package."""
    pkg = Path(chocaff.__file__).resolve().parent
    if pkg.parent == REPO:
        pytest.skip("chocaff is imported from the source tree (editable install); .ci/run tests the wheel")
    for name in assets.BUNDLED_FOLDERS:
        assert assets.data_dir(name).is_relative_to(pkg / "_bundled"), name


def test_installed_chocaff_works_outside_the_clone(tmp_path):
    """A user's folder, nothing of the clone in reach: label a mesh, then render a few frames from the bundled data."""
    import trimesh

    work = tmp_path / "elsewhere"
    work.mkdir()
    cup = trimesh.creation.annulus(r_min=0.03, r_max=0.033, height=0.1)
    base = trimesh.creation.cylinder(radius=0.033, height=0.005)
    base.apply_translation([0, 0, -0.0475])
    trimesh.util.concatenate([cup, base]).export(work / "cup.obj")

    out = _chocaff("label-mesh", "cup.obj", "--category", "nonstem", "-o", "cup.usdc", cwd=work)
    assert out.returncode == 0, out.stderr
    assert (work / "cup.usdc").stat().st_size > 0

    out = _chocaff("render", "--out", "data", "--limit", "3", "--workers", "1", "--no-progress", cwd=work)
    assert out.returncode == 0, out.stderr + out.stdout
    card = json.loads((work / "data" / "dataset.json").read_text())
    assert card["counts"]["total"] == 3
    assert card["chocaff_version"] == chocaff.__version__
    labels = sorted((work / "data").glob("*/label/*.png"))
    assert len(labels) == 3
