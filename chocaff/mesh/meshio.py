"""Read a user's container mesh (any trimesh format, or USD) into one trimesh, in metres and z up.

Vertices and faces are kept exactly as in the file (trimesh `process=False`: no
welding, no reordering, no dropped faces), because labels are per face and the
output must keep the input's geometry. The only changes are the conversions the
user asks for (`up`, `unit`), or that `auto` detects; what was done is returned
as a record and written into the USD customData.

`up` (which input axis points up; the output is z up):
  x | y | z | -x | -y | -z   rotate that axis onto +z (z: nothing happens).
  auto   USD: the stage's upAxis. Others, for open containers (nonstem, stem):
         the axis direction, among the six, whose quick labelling finds the
         largest cavity (the opening faces up); ties (within 10%) go to the
         format's convention (glTF/GLB: +y), then to +z. Boxes have no opening:
         glTF/GLB +y, everything else +z.
`unit` (the input's length unit; the output is metres):
  m | cm | mm   scale by 1, 0.01, 0.001.
  auto   USD: the stage's metersPerUnit. Others, from the bounding-box
         diagonal d in file units (hand-held containers are 0.1-0.4 m across):
         d <= 2.5 -> metres, 2.5 < d <= 80 -> centimetres, d > 80 -> millimetres.
"""

from __future__ import annotations

from chocaff._compat import renamed

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import trimesh

from chocaff.core.classes import Category
from chocaff.core.errors import ChocaffError
from chocaff.core.images import sha256_file

UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
UP_CHOICES = ("x", "y", "z", "-x", "-y", "-z", "auto")
UNIT_CHOICES = ("m", "cm", "mm", "auto")
USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
#: Proper rotations taking each input axis direction onto +z.
_TO_Z_UP: dict[str, np.ndarray] = {
    "z": np.eye(3),
    "-z": np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]], float),
    "y": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float),
    "-y": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float),
    "x": np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float),
    "-x": np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float),
}


@dataclass(frozen=True)
class LoadedMesh:
    """A mesh read from a file, after the requested conversions."""

    mesh: trimesh.Trimesh
    path: Path
    sha256: str
    conversion: dict[str, Any]  # {"up": "y", "up_source": "auto: stage upAxis", "scale": 0.001, ...}
    material: dict[str, Any] | None = None
    meta: dict[str, Any] = field(default_factory=dict)  # chocaff customData when the input is a labelled USD
    #: Every other file a USD input composed (sublayers, references, payloads) -> sha256, so the
    #: provenance covers what was actually read, not only the wrapper file.
    composed: dict[str, str] = field(default_factory=dict)


def parse_category(value: "str | int | Category", path: "str | Path | None" = None) -> Category:
    try:
        return Category.parse(value)
    except ValueError as exc:
        raise ChocaffError(str(exc), path) from None


# ----------------------------------------------------------------------------- reading


def _read_trimesh_file(path: Path) -> tuple[trimesh.Trimesh, str | None]:
    """One mesh from a trimesh-readable file; scenes are flattened with their transforms."""
    try:
        loaded = cast(trimesh.Scene, trimesh.load(str(path), process=False, force="scene"))  # force: always a Scene
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for bad files
        raise ChocaffError(f"cannot read mesh ({type(exc).__name__}: {' '.join(str(exc).split())[:160]})", path) from None
    geoms = []
    for node in loaded.graph.nodes_geometry:
        transform, name = loaded.graph[node]
        g = loaded.geometry[name]
        if not isinstance(g, trimesh.Trimesh) or len(g.faces) == 0:
            continue
        g = g.copy()
        if not np.allclose(transform, np.eye(4)):
            g.apply_transform(transform)
        geoms.append(g)
    if not geoms:
        raise ChocaffError("no triangles in file (empty, or only points/lines)", path)
    if len(geoms) == 1:
        return geoms[0], None
    # trimesh packs the parts' images (and plain colours) into one atlas, remapping their UVs
    # Merging parts keeps the geometry always; where trimesh cannot keep their UVs (texture + colour parts, or
    # an error), the loss is never silent: the warning is printed by label-mesh and recorded in the USD.
    try:
        mesh = cast(trimesh.Trimesh, trimesh.util.concatenate(geoms))  # of Trimeshes: a Trimesh
        reason = "trimesh merged their visuals without UVs" if _has_uv(geoms) and not _has_uv([mesh]) else None
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for unmergeable visuals
        mesh = cast(trimesh.Trimesh, trimesh.util.concatenate([trimesh.Trimesh(g.vertices, g.faces, process=False) for g in geoms]))
        reason = " ".join(f"{type(exc).__name__}: {exc}".split())[:120]
    if reason is None:
        return mesh, None
    return mesh, (f"its {len(geoms)} parts could not be merged with their UVs and materials ({reason}); "
                  "UVs and materials were dropped (merge the parts in a mesh editor to keep them)")


def _has_uv(meshes: "list[trimesh.Trimesh]") -> bool:
    return any((uv := getattr(m.visual, "uv", None)) is not None and len(uv) for m in meshes)


def _read_usd_file(path: Path) -> tuple[trimesh.Trimesh, dict[str, Any]]:
    """All Mesh prims of a USD stage in world space (with the maps of their UsdUVTexture shaders), with the
    stage's up axis and unit."""
    from pxr import UsdGeom

    from chocaff.mesh import usd_io
    from chocaff.mesh.textures import attach

    stage, _ = usd_io.open_stage(path)
    parts: list[trimesh.Trimesh] = []
    meta: dict[str, Any] = {}
    problems: list[str] = []
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh) and UsdGeom.Imageable(prim).ComputeVisibility() != UsdGeom.Tokens.invisible:
            m, _ = usd_io.mesh_from_usd_prim(UsdGeom.Mesh(prim), path, world=True)
            if isinstance(m.visual, trimesh.visual.TextureVisuals):
                maps, missing = usd_io.bound_maps(UsdGeom.Mesh(prim), path)
                problems += missing
                if maps:
                    attach(m, m.visual.uv, maps)
            parts.append(m)
            if not meta:
                custom = dict(prim.GetCustomData())
                if "category" in custom or usd_io.META_JSON_KEY in custom:
                    meta = usd_io.decode_meta(custom)
    if not parts:
        raise ChocaffError("no Mesh prim with faces in USD stage", path)
    mesh = parts[0] if len(parts) == 1 else cast(trimesh.Trimesh, trimesh.util.concatenate(parts))
    info = {
        "texture_problems": problems,
        "up": "z" if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z else "y",
        "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)),
        "meta": meta,
        "composed": _composed_files(stage, path),
    }
    return mesh, info


def _composed_files(stage, path: Path) -> dict[str, str]:
    """Every file layer the stage composed besides `path` itself -> sha256 (names relative to its folder
    where possible)."""
    root = Path(path).resolve()
    out: dict[str, str] = {}
    for layer in stage.GetUsedLayers():
        real = getattr(layer, "realPath", "") or ""
        if layer.anonymous or not real or Path(real).resolve() == root or not Path(real).is_file():
            continue
        try:
            name = Path(real).resolve().relative_to(root.parent).as_posix()
        except ValueError:
            name = str(Path(real).resolve())
        out[name] = sha256_file(real)
    return dict(sorted(out.items()))


def _material_from_visual(mesh: trimesh.Trimesh) -> dict[str, Any] | None:
    """The chocaff material record from a trimesh material (PBR or simple), if any."""
    visual = mesh.visual
    mat = getattr(visual, "material", None)
    rgba = None
    metallic, roughness = 0.0, 0.5
    if mat is not None:
        if isinstance(mat, trimesh.visual.material.PBRMaterial):
            if mat.baseColorFactor is not None:
                rgba = np.asarray(mat.baseColorFactor, float) / (255.0 if np.asarray(mat.baseColorFactor).dtype == np.uint8 else 1.0)
            metallic = float(mat.metallicFactor if mat.metallicFactor is not None else 0.0)
            roughness = float(mat.roughnessFactor if mat.roughnessFactor is not None else 0.5)
        elif getattr(mat, "diffuse", None) is not None:
            rgba = np.asarray(mat.diffuse, float) / 255.0
    elif isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind in ("face", "vertex"):
        rgba = np.asarray(visual.main_color, float) / 255.0
    if rgba is None:
        return None
    rgba = np.concatenate([rgba, [1.0]])[:4] if len(rgba) == 3 else rgba[:4]
    opacity = float(rgba[3])
    kind = "glass" if opacity < 0.6 else "metal" if metallic > 0.5 else "plastic"
    return {
        "kind": kind,
        "base_color": [round(float(c), 6) for c in rgba[:3]],
        "opacity": round(opacity, 6),
        "roughness": round(roughness, 6),
        "metallic": round(metallic, 6),
        "ior": 1.5,
    }


def validate_mesh(mesh: trimesh.Trimesh, path: Path) -> None:
    """Reject meshes no labeller can work on, with a message naming the file."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces)
    if len(f) == 0 or len(v) == 0:
        raise ChocaffError("no triangles in file", path)
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise ChocaffError(f"{int(bad.sum())} vertices have NaN or infinite coordinates", path)
    if f.min() < 0 or f.max() >= len(v):
        raise ChocaffError("faces index vertices that do not exist", path)
    tri = v[f]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    scale = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    if scale == 0 or not (area2 > (scale * 1e-9) ** 2).any():
        raise ChocaffError(f"all {len(f)} faces are degenerate (zero area)", path)


# ----------------------------------------------------------------------------- conversions


def unit_scale(unit: str, mesh: trimesh.Trimesh, usd_meters_per_unit: float | None) -> tuple[float, str]:
    """(scale to metres, how it was decided)."""
    if unit in UNITS:
        return UNITS[unit], f"--unit {unit}"
    if unit != "auto":
        raise ValueError(unit)
    if usd_meters_per_unit is not None:
        return usd_meters_per_unit, "auto: stage metersPerUnit"
    d = float(np.linalg.norm(mesh.extents))
    if d <= 2.5:
        return 1.0, f"auto: diagonal {d:.4g} -> metres"
    if d <= 80:
        return 0.01, f"auto: diagonal {d:.4g} -> centimetres"
    return 0.001, f"auto: diagonal {d:.4g} -> millimetres"


def rotated(mesh: trimesh.Trimesh, up: str) -> trimesh.Trimesh:
    """A copy with input axis `up` turned onto +z (vertex and face order kept)."""
    out = mesh.copy()
    if up != "z":
        t = np.eye(4)
        t[:3, :3] = _TO_Z_UP[up]
        out.apply_transform(t)
    return out


def detect_up(mesh: trimesh.Trimesh, category: Category, prior: str) -> tuple[str, dict[str, float]]:
    """The axis direction that puts the opening on top: the one whose quick labelling
    finds the most cavity area. `prior` wins ties within 10%."""
    from chocaff.mesh.labeller import C, label_faces

    if not category.is_open:
        return prior, {}
    areas = mesh.area_faces
    scores: dict[str, float] = {}
    for axis in _TO_Z_UP:
        m = rotated(mesh, axis)
        r = label_faces(m, category, rays_per_side=16, max_rays=400_000, lid_levels=())
        scores[axis] = float(areas[r.labels == C].sum())
    best = max(scores.values())
    if best <= 0:
        return prior, scores
    near = [a for a in (prior, "z", *_TO_Z_UP) if scores[a] >= 0.9 * best]
    return near[0], scores


def read_mesh(path: "str | Path", *, category: "Category | str" = Category.NONSTEM, up: str = "z",
              unit: str = "m") -> LoadedMesh:
    """Read `path` and apply the up-axis and unit conversions (see the module docstring)."""
    path = Path(path)
    category = parse_category(category, path)
    up, unit = str(up).lower(), str(unit).lower()
    if up not in UP_CHOICES:
        raise ChocaffError(f"unknown up axis {up!r} (expected one of {', '.join(UP_CHOICES)})", path)
    if unit not in UNIT_CHOICES:
        raise ChocaffError(f"unknown unit {unit!r} (expected one of {', '.join(UNIT_CHOICES)})", path)
    if path.is_dir():
        raise ChocaffError("is a directory, expected a mesh file (give the files inside it, e.g. DIR/*.obj)", path)
    if not path.is_file():
        raise ChocaffError("file not found", path)
    if path.stat().st_size == 0:
        raise ChocaffError("file is empty", path)

    usd_info: dict[str, Any] = {}
    merge_warning = None
    if path.suffix.lower() in USD_SUFFIXES:
        mesh, usd_info = _read_usd_file(path)
    else:
        mesh, merge_warning = _read_trimesh_file(path)
    validate_mesh(mesh, path)
    from chocaff.mesh.textures import missing_maps, normalise

    mesh = normalise(mesh)
    map_problems = usd_info.get("texture_problems", []) if usd_info else missing_maps(path)
    meta = usd_info.get("meta", {})
    material = meta.get("material") if isinstance(meta.get("material"), dict) else _material_from_visual(mesh)

    scale, scale_how = unit_scale(unit, mesh, usd_info.get("meters_per_unit"))
    if scale != 1.0:
        mesh = mesh.copy()
        mesh.apply_scale(scale)

    conversion: dict[str, Any] = {"unit": unit, "scale": scale, "unit_source": scale_how}
    if up == "auto":
        prior = usd_info.get("up") or ("y" if path.suffix.lower() in (".glb", ".gltf") else "z")
        scores: dict[str, float]
        if usd_info:
            chosen, how, scores = prior, "auto: stage upAxis", {}
        else:
            chosen, scores = detect_up(mesh, category, prior)
            how = "auto: largest cavity" if scores else f"auto: format convention ({prior})"
        conversion.update({"up": chosen, "up_source": how})
        if scores:
            conversion["up_scores"] = {k: round(v, 9) for k, v in scores.items()}
    else:
        chosen = up
        conversion.update({"up": up, "up_source": f"--up {up}"})
    if chosen != "z":
        mesh = rotated(mesh, chosen)
    conversion["changed"] = bool(chosen != "z" or scale != 1.0)
    warnings = ([merge_warning] if merge_warning else []) + list(map_problems)
    if warnings:
        conversion["warnings"] = warnings
    return LoadedMesh(mesh=mesh, path=path, sha256=sha256_file(path), conversion=conversion,
                      material=material, meta=meta, composed=usd_info.get("composed", {}))


def quick_face_count(path: "str | Path") -> int | None:
    """The face count a mesh file declares, read from its header (or by counting records), None if unknown.

    Why: refusing an oversized scan must take well under a second, while parsing it takes minutes.
    Polygons count once each, so the count never overstates what the file holds in triangles.
    """
    import json
    import re

    path = Path(path)
    suffix = path.suffix.lower()
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(1 << 16)
            if suffix == ".stl":
                n = int.from_bytes(head[80:84], "little") if len(head) >= 84 else -1
                if size == 84 + 50 * n:
                    return n
                fh.seek(0)
                return _count_token(fh, b"endfacet")
            if suffix == ".ply":
                m = re.search(rb"element\s+face\s+(\d+)", head.split(b"end_header")[0])
                return int(m.group(1)) if m else None
            if suffix == ".off":
                lines = [ln.split(b"#")[0].split() for ln in head.splitlines()]
                words = [w for ln in lines for w in ln]
                if words and words[0].upper().endswith(b"OFF"):
                    return int(words[2]) if len(words) > 2 and words[0].upper() == b"OFF" else None
                return None
            if suffix == ".obj":
                fh.seek(0)
                return _count_token(fh, b"\nf ") + int(head.startswith(b"f "))
            if suffix in (".glb", ".gltf"):
                if suffix == ".glb":
                    n = int.from_bytes(head[12:16], "little")
                    fh.seek(20)
                    doc = json.loads(fh.read(n))
                else:
                    fh.seek(0)
                    doc = json.loads(fh.read())
                total = 0
                for mesh in doc.get("meshes", []):
                    for prim in mesh.get("primitives", []):
                        if prim.get("mode", 4) != 4:
                            continue
                        acc = prim["indices"] if "indices" in prim else prim["attributes"]["POSITION"]
                        total += int(doc["accessors"][acc]["count"]) // 3
                return total
    except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError):
        return None
    return None


def _count_token(fh, token: bytes) -> int:
    n, tail = 0, b""
    for chunk in iter(lambda: fh.read(1 << 24), b""):
        buf = tail + chunk
        n += buf.count(token)
        tail = buf[-(len(token) - 1):]
    return n


def size_warning(mesh: trimesh.Trimesh) -> str | None:
    """A hint when the size in metres is implausible for a hand-held container."""
    d = float(np.linalg.norm(mesh.extents))
    if d > 2.5:
        return f"mesh is {d:.3g} m across; if it is in mm or cm pass --unit mm|cm|auto"
    if d < 0.02:
        return f"mesh is only {d * 1000:.3g} mm across; check --unit"
    return None


__all__ = [
    "LoadedMesh", "read_mesh", "parse_category", "validate_mesh", "unit_scale", "rotated", "detect_up",
    "size_warning", "UP_CHOICES", "UNIT_CHOICES",
]


__getattr__ = renamed(__name__, {"load_mesh": "read_mesh"})  # 0.1's verbs, for one release
