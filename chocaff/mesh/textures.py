"""A scan's own texture maps: found in the file it came from, carried on the mesh, checked where they are read.

Why: a scan (YCB, Google Scanned Objects, a user's photogrammetry) is mostly its texture; a labelled USD
that kept the UVs but dropped the image would render a red glazed dish as a grey one. The maps travel on
the trimesh mesh itself (`mesh.visual.material`, a PBR material: base colour, normal, metallic-roughness),
which is where trimesh puts what an OBJ's MTL (`map_Kd`, `norm`/`map_Bump`, `map_Pr`/`map_Ns`), a glTF/GLB
(`baseColorTexture`, `normalTexture`, `metallicRoughnessTexture`) or, through `chocaff.mesh.usd_io`, a USD
(`UsdUVTexture`) names; a mesh made of several parts gets one packed atlas from trimesh.

Roles: `base_color` (RGB, sRGB), `normal` (RGB, tangent space), `roughness` (grey, linear). What does not
decode, or is named but missing, is one warning naming the file (`missing_maps`), never a silent grey.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import trimesh

ROLES = ("base_color", "normal", "roughness")
#: Larger maps are halved until they fit: a hand-held container is never more than a few hundred pixels
#: tall in a 640x480 frame, and each map is decoded into every worker.
MAX_SIDE = 2048
#: MTL statements naming a map, by the role chocaff keeps (others are ignored, and said so nowhere).
_MTL_MAPS = {"map_kd": "base_color", "norm": "normal", "map_bump": "normal", "bump": "normal", "map_pr": "roughness"}


def image_array(image, mode: str) -> np.ndarray | None:
    """A PIL image (or array) as uint8 RGB / grey, halved until no side exceeds MAX_SIDE; None if it is none."""
    if image is None:
        return None
    from PIL import Image

    if not isinstance(image, Image.Image):
        image = Image.fromarray(np.asarray(image))
    while max(image.size) > MAX_SIDE:
        image = image.resize((max(1, image.size[0] // 2), max(1, image.size[1] // 2)), Image.Resampling.BOX)
    return np.ascontiguousarray(np.asarray(image.convert(mode), dtype=np.uint8))


def maps_of(mesh: trimesh.Trimesh) -> dict[str, np.ndarray]:
    """The texture maps of a mesh with UVs (role -> uint8 image); empty for a mesh without UVs or maps."""
    visual = mesh.visual
    uv = getattr(visual, "uv", None)
    if uv is None or len(uv) != len(mesh.vertices):
        return {}
    mat = getattr(visual, "material", None)
    out: dict[str, np.ndarray] = {}
    if isinstance(mat, trimesh.visual.material.PBRMaterial):
        base = image_array(mat.baseColorTexture, "RGB")
        if base is not None:
            out["base_color"] = base
        normal = image_array(mat.normalTexture, "RGB")
        if normal is not None:
            out["normal"] = normal
        mr = image_array(mat.metallicRoughnessTexture, "RGB")
        if mr is not None:
            out["roughness"] = np.ascontiguousarray(mr[:, :, 1])  # glTF: roughness in G, metallic in B
    elif isinstance(mat, trimesh.visual.material.SimpleMaterial):
        base = image_array(mat.image, "RGB")
        if base is not None and not _placeholder(base):
            out["base_color"] = base
    return out


def _placeholder(image: np.ndarray) -> bool:
    """trimesh's stand-in for a mesh with UVs and no image (`empty_material`: 2 x 2 pixels of one colour)."""
    return image.shape[0] * image.shape[1] <= 4 and bool((image == image.reshape(-1, image.shape[-1])[0]).all())


def attach(mesh: trimesh.Trimesh, uv: np.ndarray, maps: dict[str, np.ndarray]) -> None:
    """Put `maps` (role -> uint8 image) and per-vertex `uv` on `mesh` (in place), as trimesh carries them."""
    from PIL import Image

    def pil(role: str, mode: str):
        img = maps.get(role)
        return None if img is None else Image.fromarray(np.asarray(img, np.uint8)).convert(mode)

    rough = maps.get("roughness")
    mr = None
    if rough is not None:
        g = np.asarray(rough, np.uint8)
        mr = Image.fromarray(np.stack([np.zeros_like(g), g, np.zeros_like(g)], axis=-1))
    material = trimesh.visual.material.PBRMaterial(
        baseColorFactor=[255, 255, 255, 255], baseColorTexture=pil("base_color", "RGB"),
        normalTexture=pil("normal", "RGB"), metallicRoughnessTexture=mr)
    mesh.visual = trimesh.visual.TextureVisuals(uv=np.asarray(uv, np.float64), material=material)


def normalise(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """`mesh` with its maps as one PBR material (an OBJ's SimpleMaterial image becomes the base colour)."""
    maps = maps_of(mesh)
    visual = mesh.visual
    if maps and isinstance(visual, trimesh.visual.TextureVisuals) and not isinstance(
            visual.material, trimesh.visual.material.PBRMaterial):
        attach(mesh, np.asarray(visual.uv), maps)
    return mesh


def missing_maps(path: Path) -> list[str]:
    """Maps a mesh file names that cannot be read: one line each, naming the file (OBJ's MTL files and glTF's
    external images; GLB and USD are checked where they are decoded)."""
    path = Path(path)
    suffix = path.suffix.lower()
    problems: list[str] = []
    if suffix == ".obj":
        for mtl in _mtl_files(path):
            if not mtl.is_file():
                problems.append(f"material library {mtl} named by {path.name} is missing: its texture maps are lost")
                continue
            for role, name in _mtl_maps(mtl):
                problems.extend(_check_image(mtl.parent / name, f"{role} map named by {mtl.name}"))
    elif suffix == ".gltf":
        from chocaff.core.jsonio import read_json

        try:
            doc = read_json(path, "glTF")
        except Exception:  # noqa: BLE001 - the mesh reader reports an unreadable file itself
            return []
        for img in doc.get("images", []) if isinstance(doc, dict) else []:
            uri = img.get("uri") if isinstance(img, dict) else None
            if isinstance(uri, str) and not uri.startswith("data:"):
                problems.extend(_check_image(path.parent / uri, f"image named by {path.name}"))
    return problems


def _check_image(image: Path, what: str) -> list[str]:
    if not image.is_file():
        return [f"{what} is missing: {image} (the mesh is drawn without it)"]
    try:
        from PIL import Image

        with Image.open(image) as im:
            im.load()
    except Exception as exc:  # noqa: BLE001 - PIL raises many types for a broken image
        return [f"{what} cannot be read: {image} ({type(exc).__name__}; the mesh is drawn without it)"]
    return []


def _mtl_files(obj: Path) -> list[Path]:
    out: list[Path] = []
    with open(obj, "rb") as fh:
        for raw in fh:
            line = raw.decode("utf-8", "replace").strip()
            if line.startswith("mtllib "):
                out.extend(obj.parent / name for name in line[7:].split())
    return out


def _mtl_maps(mtl: Path) -> list[tuple[str, str]]:
    """(role, file name) of each map statement in an MTL file (options such as `-bm 1.0` skipped)."""
    out: list[tuple[str, str]] = []
    for raw in mtl.read_text("utf-8", "replace").splitlines():
        words = raw.strip().split()
        if len(words) < 2 or words[0].lower() not in _MTL_MAPS:
            continue
        name = " ".join(w for w in _strip_options(words[1:]))
        if name:
            out.append((_MTL_MAPS[words[0].lower()], name))
    return out


def _strip_options(words: list[str]) -> list[str]:
    """MTL map options (`-bm 0.5`, `-o 0 0 0`, ...) before the file name."""
    i = 0
    while i < len(words) and re.fullmatch(r"-[a-z_]+", words[i]):
        i += 1
        while i < len(words) and re.fullmatch(r"[-+]?[0-9.eE+-]+|on|off", words[i]):
            i += 1
    return words[i:]


def file_name(usd: Path, role: str) -> str:
    """The map's file beside a labelled USD: `<usd stem>.<role>.png`."""
    return f"{Path(usd).stem}.{role}.png"
