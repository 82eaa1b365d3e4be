"""Labelled meshes in OpenUSD: the only module that touches `pxr` for labels.

Layout of a file written here (so any USD tool shows the labels):

    /<Name>                      Xform, the stage's defaultPrim (kind component)
        mesh                     Mesh: points, faceVertexCounts/Indices, normals, primvars:st
            graspable, contain   GeomSubset family "affordance" (face, partition), each labelled
                                 affordance = <part> and class = <part>
        Looks/material           UsdPreviewSurface bound to the mesh

Semantic labels (so Omniverse, Isaac Sim 4 and 5 and Replicator show them without settings): the mesh
carries its object class (the CHOC category: box, nonstem, stem) under the type `class`, which Replicator's
writers use by default; each affordance subset carries its part under `class` and `affordance`. Every label
is written twice, in both schema generations: UsdSemantics' LabelsAPI (`SemanticsLabelsAPI:<taxonomy>`,
`semantics:labels:<taxonomy>`, read by Isaac Sim 5+) and the legacy SemanticsAPI that Isaac Sim < 5 reads
(`SemanticsAPI:<type>` in apiSchemas with string attributes `semantic:<type>:params:semanticType` and
`semantic:<type>:params:semanticData`; its schema is not in usd-core, so the attributes are authored as
Isaac Sim's own files have them).

Stage metadata: upAxis Z, metersPerUnit 1. The mesh prim's customData holds the
provenance (category, object id, source file and sha256, chocaff version,
labelling method and parameters, overrides, material). Nested lists cannot be
scene-description values, so the exact record is also kept as canonical JSON in
`chocaff:meta_json`; readers prefer it, which makes meta round-trip unchanged.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from chocaff import __version__
from chocaff.core.atomic import atomic_path
from chocaff.core.classes import CLASSES, Affordance, Category
from chocaff.core.errors import ChocaffError
from chocaff.mesh.labelled import LabelledMesh

FAMILY = "affordance"
TAXONOMY = "affordance"
CLASS_TAXONOMY = "class"  # the semantic type Replicator's writers and Isaac Sim's viewers use by default
META_JSON_KEY = "chocaff:meta_json"
SUFFIXES = (".usda", ".usdc", ".usd")
SUBSET_NAMES: dict[int, str] = {int(Affordance.GRASPABLE): CLASSES[1].name, int(Affordance.CONTAIN): CLASSES[2].name}


# ----------------------------------------------------------------------------- helpers


def _prim_name(name: str) -> str:
    """A valid USD identifier from a free-form object name."""
    from pxr import Tf

    ident = Tf.MakeValidIdentifier(name or "Container")
    return ident if ident[0].isalpha() else f"C_{ident}"


def _to_scene_value(value: Any) -> Any:
    """Best-effort conversion of a JSON value into something customData accepts.

    Dicts stay dicts; flat lists of numbers/strings become typed arrays; anything
    else (nested lists, lists of dicts, None) becomes its JSON text. The exact
    record lives in META_JSON_KEY, so this only serves people browsing the file.
    """
    from pxr import Vt

    if isinstance(value, dict):
        return {str(k): _to_scene_value(v) for k, v in value.items() if v is not None}
    if isinstance(value, bool | str):
        return value
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value)
    if isinstance(value, list | tuple) and value:
        if all(isinstance(v, str) for v in value):
            return Vt.StringArray(list(value))
        if all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in value):
            return Vt.IntArray([int(v) for v in value])
        if all(isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool) for v in value):
            return Vt.DoubleArray([float(v) for v in value])
    return json.dumps(value, sort_keys=True)


def _from_scene_value(value: Any) -> Any:
    """Plain Python (dict/list/str/number) from a customData value."""
    if isinstance(value, dict):
        return {str(k): _from_scene_value(v) for k, v in value.items()}
    if isinstance(value, bool | str | int | float):
        return value
    try:
        return [_from_scene_value(v) for v in value]
    except TypeError:
        return str(value)


def _jsonable(value: Any) -> Any:
    """Meta as strict JSON (numpy scalars/arrays to Python) for META_JSON_KEY."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def _check_suffix(path: Path) -> None:
    if path.suffix.lower() not in SUFFIXES:
        raise ChocaffError(f"output must end in .usda, .usdc or .usd (got {path.suffix or 'no suffix'!r})", path)


# ----------------------------------------------------------------------------- writing


def _label_prim(prim, taxonomy: str, label: str) -> None:
    """Tag `prim` with `label` under `taxonomy` in both semantics schemas (module docstring)."""
    from pxr import Sdf, UsdSemantics, Vt

    UsdSemantics.LabelsAPI.Apply(prim, taxonomy).CreateLabelsAttr(Vt.TokenArray([label]))
    prim.AddAppliedSchema(f"SemanticsAPI:{taxonomy}")
    for param, value in (("semanticType", taxonomy), ("semanticData", label)):
        prim.CreateAttribute(f"semantic:{taxonomy}:params:{param}", Sdf.ValueTypeNames.String, custom=False).Set(value)


def build_meta(lm: LabelledMesh, *, source_name: str, source_sha256: str, method: dict) -> dict[str, Any]:
    """The customData record written for `lm` (lm.meta first, then the fixed keys)."""
    meta = _jsonable(dict(lm.meta))
    meta.pop("object_id", None)
    meta.update(
        {
            "category": lm.category.label,
            "category_id": int(lm.category),
            "name": lm.name,
            "source_file": str(source_name),
            "source_sha256": str(source_sha256),
            "chocaff_version": __version__,
            "method": _jsonable(dict(method)),
            "n_faces": int(len(lm.mesh.faces)),
            "labels": {
                name: {
                    "faces": int((lm.labels == cid).sum()),
                    "area": float(lm.mesh.area_faces[lm.labels == cid].sum()),
                }
                for cid, name in SUBSET_NAMES.items()
            },
        }
    )
    if lm.object_id is not None:
        meta["object_id"] = int(lm.object_id)
    return meta


def _uv(mesh: trimesh.Trimesh) -> np.ndarray | None:
    uv = getattr(mesh.visual, "uv", None)
    if uv is None:
        return None
    uv = np.asarray(uv, dtype=np.float64)
    if uv.shape != (len(mesh.vertices), 2) or not np.isfinite(uv).all():
        return None
    return uv


def _write_material(stage, root_path, mesh_prim, material: dict) -> None:
    from pxr import Gf, Sdf, UsdShade

    looks = stage.DefinePrim(root_path.AppendChild("Looks"), "Scope")
    mat = UsdShade.Material.Define(stage, looks.GetPath().AppendChild("material"))
    shader = UsdShade.Shader.Define(stage, mat.GetPath().AppendChild("PreviewSurface"))
    shader.CreateIdAttr("UsdPreviewSurface")
    colour = [float(c) for c in material.get("base_color", [0.8, 0.8, 0.8])][:3]
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*colour))
    shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(float(material.get("opacity", 1.0)))
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(float(material.get("roughness", 0.5)))
    shader.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(float(material.get("metallic", 0.0)))
    shader.CreateInput("ior", Sdf.ValueTypeNames.Float).Set(float(material.get("ior", 1.5)))
    maps = material.get("textures")
    if isinstance(maps, dict) and maps:
        _write_map_shaders(stage, mat, shader, maps)
    mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    UsdShade.MaterialBindingAPI.Apply(mesh_prim).Bind(mat)


#: How each map role feeds UsdPreviewSurface: (input, its type, UsdUVTexture output, scale/bias for normals).
_MAP_INPUTS = {"base_color": ("diffuseColor", "Color3f", "rgb", None),
               "normal": ("normal", "Normal3f", "rgb", ((2.0, 2.0, 2.0, 1.0), (-1.0, -1.0, -1.0, 0.0))),
               "roughness": ("roughness", "Float", "r", None)}


def _write_map_shaders(stage, mat, surface, maps: dict) -> None:
    """UsdUVTexture shaders (the image beside the USD, read on the mesh's `st`) feeding the PreviewSurface."""
    from pxr import Gf, Sdf, UsdShade

    reader = UsdShade.Shader.Define(stage, mat.GetPath().AppendChild("st_reader"))
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")  # string: UsdPreviewSurface spec 2.5
    st = reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
    for role in sorted(maps):
        if role not in _MAP_INPUTS:
            continue
        name, type_name, channel, scale_bias = _MAP_INPUTS[role]
        tex = UsdShade.Shader.Define(stage, mat.GetPath().AppendChild(f"{role}_texture"))
        tex.CreateIdAttr("UsdUVTexture")
        tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(f"./{maps[role]['file']}"))
        tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(st)
        tex.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set("repeat")
        tex.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set("repeat")
        tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB" if role == "base_color" else "raw")
        if scale_bias is not None:
            tex.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*scale_bias[0]))
            tex.CreateInput("bias", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*scale_bias[1]))
        out = tex.CreateOutput(channel, Sdf.ValueTypeNames.Float3 if channel == "rgb" else Sdf.ValueTypeNames.Float)
        surface.CreateInput(name, getattr(Sdf.ValueTypeNames, type_name)).ConnectToSource(out)


def _write_maps(path: Path, meta: dict, mesh: trimesh.Trimesh) -> list[tuple[Path, bytes]]:
    """The mesh's texture maps as PNG files beside `path` (returned, not yet written), recorded in the material
    with their sha256 (`chocaff.mesh.textures`); a textured mesh without a material gets a plain white one."""
    from chocaff.core.images import encode_png, sha256_bytes
    from chocaff.mesh import textures

    maps = textures.maps_of(mesh)
    if not maps:
        return []
    given = meta.get("material")
    material: dict[str, Any] = dict(given) if isinstance(given, dict) else {
        "kind": "plastic", "base_color": [1.0, 1.0, 1.0], "opacity": 1.0, "roughness": 0.5, "metallic": 0.0,
        "ior": 1.5}
    files, record = [], {}
    for role in textures.ROLES:
        if role not in maps:
            continue
        data = encode_png(maps[role])
        name = textures.file_name(path, role)
        h, w = maps[role].shape[:2]
        record[role] = {"file": name, "sha256": sha256_bytes(data), "width": int(w), "height": int(h)}
        files.append((path.parent / name, data))
    meta["material"] = {**material, "textures": record}
    return files


def write_labelled_usd(
    path: "str | Path", lm: LabelledMesh, *, source_name: str, source_sha256: str, method: dict
) -> list[Path]:
    """Write `lm` as a labelled USD stage (.usda text or .usdc binary), atomically; returns the files written
    (the USD, then its texture maps: `<stem>.<role>.png` beside it, see `chocaff.mesh.textures`).

    Each file is written only when complete (chocaff.core.atomic), and its bytes depend
    only on the inputs, so rebuilding the library gives identical files.
    """
    from pxr import Gf, Kind, Sdf, Usd, UsdGeom, Vt

    path = Path(path)
    _check_suffix(path)
    mesh = lm.mesh
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0 or not np.isfinite(verts).all():
        raise ChocaffError("mesh has no faces or non-finite vertices; nothing to write", path)
    meta = build_meta(lm, source_name=source_name, source_sha256=source_sha256, method=method)
    map_files = _write_maps(path, meta, mesh)

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, Sdf.Path("/" + _prim_name(lm.name)))
    stage.SetDefaultPrim(root.GetPrim())
    Usd.ModelAPI(root.GetPrim()).SetKind(Kind.Tokens.component)

    um = UsdGeom.Mesh.Define(stage, root.GetPath().AppendChild("mesh"))
    um.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(verts.astype(np.float32)))
    um.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, dtype=np.int32)))
    um.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.reshape(-1).astype(np.int32)))
    normals = np.asarray(mesh.vertex_normals, dtype=np.float32)
    um.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(normals))
    um.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    um.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    um.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    # Real meshes arrive with inconsistent winding; render both sides.
    um.CreateDoubleSidedAttr(True)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    um.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))

    uv = _uv(mesh)
    if uv is not None:
        pv = UsdGeom.PrimvarsAPI(um).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex)
        pv.Set(Vt.Vec2fArray.FromNumpy(uv.astype(np.float32)))

    material = meta.get("material")
    colour = [0.8, 0.8, 0.8] if not isinstance(material, dict) else list(material.get("base_color", [0.8] * 3))[:3]
    um.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, colour))]))
    if isinstance(material, dict):
        um.CreateDisplayOpacityAttr(Vt.FloatArray([float(material.get("opacity", 1.0))]))
        _write_material(stage, root.GetPath(), um.GetPrim(), material)

    for cid, name in SUBSET_NAMES.items():
        idx = np.flatnonzero(lm.labels == cid).astype(np.int32)
        subset = UsdGeom.Subset.CreateGeomSubset(
            um, name, UsdGeom.Tokens.face, Vt.IntArray.FromNumpy(idx), FAMILY, UsdGeom.Tokens.partition
        )
        _label_prim(subset.GetPrim(), TAXONOMY, name)
        _label_prim(subset.GetPrim(), CLASS_TAXONOMY, name)
    UsdGeom.Subset.SetFamilyType(um, FAMILY, UsdGeom.Tokens.partition)
    _label_prim(um.GetPrim(), CLASS_TAXONOMY, lm.category.label)

    custom = {k: _to_scene_value(v) for k, v in meta.items() if v is not None}
    custom[META_JSON_KEY] = json.dumps(meta, sort_keys=True, allow_nan=False)
    um.GetPrim().SetCustomData(custom)
    root.GetPrim().SetCustomDataByKey("category", lm.category.label)

    written: list[Path] = []
    try:
        from chocaff.core.atomic import write_bytes

        for file, data in map_files:  # the maps first: a USD on disk always finds its images
            write_bytes(file, data)
            written.append(file)
        with atomic_path(path) as tmp:
            if not stage.GetRootLayer().Export(str(tmp)):
                raise ChocaffError("USD export failed", path)
    except BaseException:
        for file in written:
            file.unlink(missing_ok=True)
        raise
    return [path, *written]


# ----------------------------------------------------------------------------- reading


def open_layer(path: "str | Path"):
    """The root layer of the USD file at `path`, read fresh from disk: the one place chocaff opens USD.

    The layer keeps its real identifier (not an anonymous copy), so references
    and sublayers resolve relative to the file; a layer the registry still holds
    from an earlier read is force-reloaded, so a rewritten file is never served stale.
    """
    from pxr import Sdf

    path = Path(path)
    if path.is_dir():
        raise ChocaffError("is a directory, expected a USD file", path)
    if not path.is_file():
        raise ChocaffError("file not found", path)
    try:
        layer = Sdf.Layer.Find(str(path))
        if layer is not None:
            layer.Reload(force=True)
        else:
            layer = Sdf.Layer.FindOrOpen(str(path))
    except Exception as exc:  # noqa: BLE001 - pxr raises Tf.ErrorException
        raise ChocaffError(f"cannot read USD ({' '.join(str(exc).split())[:200]})", path) from None
    if layer is None:
        raise ChocaffError("cannot read USD", path)
    return layer


def open_stage(path: "str | Path"):
    """(stage, root layer) of the USD file at `path`, composed (see `open_layer`)."""
    from pxr import Usd

    layer = open_layer(path)
    try:
        stage = Usd.Stage.Open(layer)
    except Exception as exc:  # noqa: BLE001 - pxr raises Tf.ErrorException
        raise ChocaffError(f"cannot compose USD ({' '.join(str(exc).split())[:200]})", path) from None
    if stage is None:
        raise ChocaffError("cannot read USD", path)
    return stage, layer


def decode_meta(custom: dict) -> dict[str, Any]:
    if META_JSON_KEY in custom:
        return json.loads(custom[META_JSON_KEY])
    return {k: _from_scene_value(v) for k, v in custom.items()}


def _find_label_mesh(stage, path: Path):
    """The first Mesh prim carrying an affordance subset family (else the first Mesh)."""
    from pxr import UsdGeom

    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    if not meshes:
        raise ChocaffError("no Mesh prim in USD stage", path)
    for m in meshes:
        if FAMILY in UsdGeom.Subset.GetAllGeomSubsetFamilyNames(m):
            return m
    return meshes[0]


def _triangulate(counts: np.ndarray, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate polygons; also return, per triangle, the polygon it came from."""
    if len(counts) and (counts == 3).all():
        return indices.reshape(-1, 3), np.arange(len(counts))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    tris, owner = [], []
    for f, (s, c) in enumerate(zip(starts, counts)):
        for k in range(1, int(c) - 1):
            tris.append((indices[s], indices[s + k], indices[s + k + 1]))
            owner.append(f)
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3), np.asarray(owner, dtype=np.int64)


def mesh_from_usd_prim(usd_mesh, path: Path, *, world: bool = False) -> tuple[trimesh.Trimesh, np.ndarray]:
    """A trimesh (process=False: vertex and face order kept) from a UsdGeom.Mesh.

    Returns the mesh and, per triangle, the index of the USD face it came from
    (identity for triangle meshes), so face-indexed data (subsets) can follow.
    `world` applies the prim's local-to-world transform.
    """
    from pxr import Usd, UsdGeom

    t = Usd.TimeCode.Default()
    pts = usd_mesh.GetPointsAttr().Get(t)
    counts = usd_mesh.GetFaceVertexCountsAttr().Get(t)
    idx = usd_mesh.GetFaceVertexIndicesAttr().Get(t)
    if pts is None or counts is None or idx is None or len(pts) == 0 or len(counts) == 0:
        raise ChocaffError(f"Mesh prim {usd_mesh.GetPath()} has no points or faces", path)
    verts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    counts_np = np.asarray(counts, dtype=np.int64)
    idx_np = np.asarray(idx, dtype=np.int64)
    if counts_np.sum() != len(idx_np) or (idx_np < 0).any() or (idx_np >= len(verts)).any():
        raise ChocaffError(f"Mesh prim {usd_mesh.GetPath()} has inconsistent face indices", path)
    if (counts_np < 3).any():
        keep_poly = counts_np >= 3
        corner_keep = np.repeat(keep_poly, counts_np)
        # faces with < 3 corners carry no area; drop them but keep numbering for the rest
        owner_map = np.flatnonzero(keep_poly)
        faces, owner = _triangulate(counts_np[keep_poly], idx_np[corner_keep])
        owner = owner_map[owner]
    else:
        faces, owner = _triangulate(counts_np, idx_np)
    if usd_mesh.GetOrientationAttr().Get(t) == UsdGeom.Tokens.leftHanded:
        faces = faces[:, ::-1]
    if world:
        m = np.asarray(usd_mesh.ComputeLocalToWorldTransform(t), dtype=np.float64)  # row-vector convention
        verts = verts @ m[:3, :3] + m[3, :3]
        if np.linalg.det(m[:3, :3]) < 0:
            faces = faces[:, ::-1]
    bad = int((~np.isfinite(verts)).any(axis=1).sum())
    if bad:  # NaN or infinite points break every later stage (bounds, fitting, GL) with no file named
        raise ChocaffError(f"Mesh prim {usd_mesh.GetPath()} has {bad} points that are not finite (NaN or "
                           "infinity)", path)

    visual = None
    st = UsdGeom.PrimvarsAPI(usd_mesh).GetPrimvar("st")
    if st and st.HasValue():
        uv = np.asarray(st.ComputeFlattened(t), dtype=np.float64).reshape(-1, 2) if st.Get(t) is not None else None
        interp = st.GetInterpolation()
        if uv is not None and interp in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying) and len(uv) == len(verts):
            visual = trimesh.visual.TextureVisuals(uv=uv)
        elif uv is not None and interp == UsdGeom.Tokens.faceVarying and len(uv) == len(idx_np) and (counts_np == 3).all():
            # one vertex per corner so the per-corner UVs survive
            verts = verts[faces.reshape(-1)]
            faces = np.arange(len(faces) * 3).reshape(-1, 3)
            visual = trimesh.visual.TextureVisuals(uv=uv)
    mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=False, visual=visual)
    return mesh, owner


def bound_maps(usd_mesh, path: Path) -> tuple[dict[str, np.ndarray], list[str]]:
    """The texture maps of a Mesh prim's bound UsdPreviewSurface (role -> uint8 image: UsdUVTexture shaders on
    diffuseColor, normal, roughness) and one line per map that is named but missing or unreadable."""
    from pxr import UsdShade

    from chocaff.core.images import check_pixel_budget
    from chocaff.mesh.textures import image_array

    material, _ = UsdShade.MaterialBindingAPI(usd_mesh.GetPrim()).ComputeBoundMaterial()
    if not material:
        return {}, []
    surface = material.ComputeSurfaceSource()[0]
    if not surface:
        return {}, []
    maps: dict[str, np.ndarray] = {}
    problems: list[str] = []
    for role, (name, _t, _c, _sb) in _MAP_INPUTS.items():
        inp = surface.GetInput(name)
        if not inp or not inp.HasConnectedSource():
            continue
        source = inp.GetConnectedSource()[0]
        tex = UsdShade.Shader(source.GetPrim())
        if not tex or tex.GetIdAttr().Get() != "UsdUVTexture":
            continue
        file_input = tex.GetInput("file")
        asset = file_input.Get() if file_input else None
        if asset is None or not asset.path:
            continue
        image = Path(asset.resolvedPath or (Path(path).parent / asset.path))
        try:
            from PIL import Image

            check_pixel_budget(image)
            with Image.open(image) as im:
                arr = image_array(im, "RGB" if role != "roughness" else "L")
        except Exception as exc:  # noqa: BLE001 - a missing file or one PIL cannot decode
            why = "is missing" if not image.is_file() else f"cannot be read ({type(exc).__name__})"
            problems.append(f"{role.replace('_', ' ')} texture {image} {why}; the mesh is drawn without it")
            continue
        if arr is not None:
            maps[role] = arr
    return maps, problems


def texture_problems(path: "str | Path") -> list[str]:
    """The lines `bound_maps` reports for a labelled USD file (empty when every map it names reads)."""
    path = Path(path)
    stage, _layer = open_stage(path)
    return bound_maps(_find_label_mesh(stage, path), path)[1]


def read_labelled_usd(path: "str | Path") -> LabelledMesh:
    """Read a labelled USD file (as written by write_labelled_usd, or any stage whose
    mesh has an `affordance` face partition) into a LabelledMesh; meta = customData."""
    from pxr import UsdGeom, UsdSemantics

    path = Path(path)
    stage, _layer = open_stage(path)
    usd_mesh = _find_label_mesh(stage, path)
    mesh, owner = mesh_from_usd_prim(usd_mesh, path)
    n_usd_faces = len(usd_mesh.GetFaceVertexCountsAttr().Get())
    meta = decode_meta(dict(usd_mesh.GetPrim().GetCustomData()))

    face_label = np.zeros(n_usd_faces, dtype=np.uint8)
    subsets = UsdGeom.Subset.GetGeomSubsets(usd_mesh, UsdGeom.Tokens.face, FAMILY)
    if not subsets:
        raise ChocaffError(f"no '{FAMILY}' GeomSubset family on {usd_mesh.GetPath()}", path)
    by_name = {name: cid for cid, name in SUBSET_NAMES.items()}
    for sub in subsets:
        prim = sub.GetPrim()
        name = prim.GetName()
        legacy = prim.GetAttribute(f"semantic:{TAXONOMY}:params:semanticData")
        if prim.HasAPI(UsdSemantics.LabelsAPI, TAXONOMY):
            tokens = UsdSemantics.LabelsAPI(prim, TAXONOMY).GetLabelsAttr().Get()
            if tokens:
                name = str(tokens[0])
        elif legacy and legacy.Get():  # only the legacy schema (a file authored for Isaac Sim 4)
            name = str(legacy.Get())
        if name not in by_name:
            raise ChocaffError(f"unknown affordance subset {name!r} (expected graspable or contain)", path)
        idx = np.asarray(sub.GetIndicesAttr().Get() or [], dtype=np.int64)
        if len(idx) and (idx.min() < 0 or idx.max() >= n_usd_faces):
            raise ChocaffError(f"subset {prim.GetPath()} indexes faces outside the mesh", path)
        if (face_label[idx] != 0).any():
            raise ChocaffError(f"subset {prim.GetPath()} overlaps another affordance subset", path)
        face_label[idx] = by_name[name]
    if (face_label == 0).any():
        raise ChocaffError(f"{int((face_label == 0).sum())} faces are in no affordance subset (not a partition)", path)

    category_value = meta.get("category", meta.get("category_id"))
    if category_value is None:
        raise ChocaffError("no category in customData", path)
    try:
        category = Category.parse(category_value)
    except ValueError as exc:
        raise ChocaffError(str(exc), path) from None
    object_id = meta.get("object_id")
    name = str(meta.get("name") or usd_mesh.GetPrim().GetParent().GetName())

    material = meta.get("material")
    maps = bound_maps(usd_mesh, path)[0] if isinstance(mesh.visual, trimesh.visual.TextureVisuals) else {}
    if maps and isinstance(mesh.visual, trimesh.visual.TextureVisuals):  # a scan's own maps (a missing one is
        from chocaff.mesh.textures import attach  # reported by `texture_problems`, and not drawn)

        attach(mesh, mesh.visual.uv, maps)
    elif isinstance(material, dict) and isinstance(mesh.visual, trimesh.visual.TextureVisuals):
        rgb = [float(c) for c in material.get("base_color", [0.8] * 3)][:3]
        # trimesh's attribute type is inferred from its __init__ (SimpleMaterial); any Material works
        mesh.visual.material = trimesh.visual.material.PBRMaterial(  # type: ignore[assignment]
            baseColorFactor=[*rgb, float(material.get("opacity", 1.0))],
            metallicFactor=float(material.get("metallic", 0.0)),
            roughnessFactor=float(material.get("roughness", 0.5)),
        )
    return LabelledMesh(
        mesh=mesh,
        labels=face_label[owner],
        category=category,
        object_id=None if object_id is None else int(object_id),
        name=name,
        meta=meta,
    )


def read_usd_info(path: "str | Path") -> dict[str, Any]:
    """The customData record of a labelled USD file, without building the mesh.

    Reads the layer with Sdf only (no stage composition, no point arrays), so
    scanning a folder of library files stays cheap.
    """
    from pxr import Sdf

    path = Path(path)
    layer = open_layer(path)

    found: list[dict] = []

    def visit(spec_path) -> None:
        if found or not spec_path.IsPrimPath():
            return
        spec = layer.GetPrimAtPath(spec_path)
        if spec is not None and spec.typeName == "Mesh" and ("category" in spec.customData or META_JSON_KEY in spec.customData):
            found.append(dict(spec.customData))

    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
    if not found:
        raise ChocaffError("no chocaff customData (category) on any Mesh prim", path)
    return decode_meta(found[0])
