"""Real containers for the library: redistributable OBJ + MTL models from Sweet Home 3D's furniture libraries,
labelled by chocaff's own labeller (a maintainer's tool, and the table of what was imported).

Why these: CHOC's objects are everyday things (a white ceramic mug, a printed cereal box, a clear tumbler),
and the procedural stand-ins of `chocaff.mesh.library` look like toys beside them. Debian's
`sweethome3d-furniture` package ships zipped furniture libraries (`.sh3f`) whose models are CC0 (Blend Swap
CC-0) or CC-BY 3.0 (Blend Swap CC-BY, Kator Legaz, Scopia), each with its author, sized in centimetres by the
library's catalogue. Each row below names one model, the size the catalogue gives it (the model is scaled
uniformly to that height, so it stands at its real size, then placed in the library's frame: base centre at the
origin, a handle along +x, `library_frame`), its CHOC category, its licence and author. Ids
start at `chocaff.mesh.label_library.OWN_ID_BASE` (1000): CHOC's 48 ids and categories stay the CHOC-AFF
protocol's (`manifests/choc_aff.toml`).

Run: ``apt-get download sweethome3d-furniture && dpkg -x sweethome3d-furniture_*.deb DEB`` then
``python -m chocaff.commands.real_models DEB/usr/share/sweethome3d/furniture cad_labels``: unzips each library,
labels each model (`chocaff.commands.label_mesh.label_one`, as `label-mesh --up y` would: the models are y
up) and writes `<id>_<name>.usdc` with its texture maps beside it, the rows of `object_datastructure.json`
and `ATTRIBUTION.md`. `chocaff build-grasps --objects 1000-1011 --add` then fits their grasps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

#: Licences as the libraries state them (their LICENSE files and catalogue headers).
CC0 = "CC0-1.0"
CC_BY_30 = "CC-BY-3.0"
CC_BY_30_US = "CC-BY-3.0-US"


@dataclass(frozen=True)
class RealModel:
    """One imported model: library (.sh3f file stem), the OBJ inside it, its catalogue size (cm) and look."""

    object_id: int
    name: str
    kind: str
    category: str  # box | nonstem | stem
    library: str
    obj: str  # path inside the .sh3f zip
    size_cm: tuple[float, float, float]  # catalogue width, depth, height
    licence: str
    author: str
    source: str  # where the author published it
    material: str = "plastic"  # chocaff material kind (its colours come from the MTL or the texture)
    opacity: float = 1.0


#: The closed bottles of these libraries (Blend Swap's yogurt bottle, baby bottle and beer bottle) are left out:
#: each is modelled with its cap on, so there is no opening for a `contain` label (label-mesh refuses them).
MODELS: tuple[RealModel, ...] = (
    RealModel(1000, "coffee_cup_saucer", "cup", "nonstem", "BlendSwap-CC-0", "blendswap-cc-0/caffe_final/caffe_final.obj",
              (10.0, 10.0, 4.3), CC0, "Reduno", "Blend Swap", "ceramic"),
    RealModel(1001, "plastic_cup", "cup", "nonstem", "BlendSwap-CC-0", "blendswap-cc-0/plasticCup/plasticCup.obj",
              (7.9, 7.9, 10.0), CC0, "Chemsciguy", "Blend Swap", "plastic"),
    RealModel(1002, "milk_carton", "milk carton", "box", "BlendSwap-CC-0", "blendswap-cc-0/tetrapak/tetrapak.obj",
              (9.55, 9.5, 26.5), CC0, "Tastykle3d (label: Emmanuel Puybaret / eTeks)", "Blend Swap", "cardboard"),
    RealModel(1003, "beer_mug", "beer glass", "nonstem", "BlendSwap-CC-0", "blendswap-cc-0/beerGlass/beerGlass.obj",
              (15.4, 10.2, 16.5), CC0, "Hedgehogpro", "Blend Swap", "glass", 0.25),
    RealModel(1004, "takeaway_cup", "cup", "nonstem", "BlendSwap-CC-BY", "blendswap-cc-by/coffee_cup/coffee_cup.obj",
              (8.5, 8.5, 13.0), CC_BY_30, "Dzerbs", "Blend Swap", "cardboard"),
    RealModel(1005, "wine_glass", "wine glass", "stem", "BlendSwap-CC-BY", "blendswap-cc-by/glass/glass.obj",
              (7.5, 7.4, 19.5), CC_BY_30, "Jay-Artist", "Blend Swap", "glass", 0.2),
    RealModel(1006, "cocktail_glass", "cocktail glass", "stem", "BlendSwap-CC-BY",
              "blendswap-cc-by/cocktailGlass/cocktailGlass.obj", (8.3, 8.3, 13.1), CC_BY_30, "Xablend1122",
              "Blend Swap", "glass", 0.2),
    RealModel(1007, "coffee_mug", "mug", "nonstem", "KatorLegaz", "katorlegaz/coffee-mug/coffee-mug.obj",
              (8.5, 12.0, 10.8), CC_BY_30_US, "Kator Legaz", "katorlegaz.com", "ceramic"),
    RealModel(1008, "glass_12oz", "tumbler", "nonstem", "KatorLegaz", "katorlegaz/12-oz-glass/12-oz-glass.obj",
              (7.0, 7.0, 9.7), CC_BY_30_US, "Kator Legaz", "katorlegaz.com", "glass", 0.2),
    RealModel(1009, "highball_glass", "tumbler", "nonstem", "KatorLegaz", "katorlegaz/highball-glass/highball-glass.obj",
              (6.0, 6.0, 12.1), CC_BY_30_US, "Kator Legaz", "katorlegaz.com", "glass", 0.2),
    RealModel(1010, "tea_cup_saucer", "cup", "nonstem", "Scopia", "scopia/cup/cup.obj", (12.0, 12.0, 6.8), CC_BY_30,
              "Scopia", "sweethome3d.com (Scopia)", "ceramic"),
    RealModel(1011, "medicine_box", "box", "box", "Scopia", "scopia/medicoscopia_box/medicoscopia_box.obj",
              (10.9, 4.3, 6.6), CC_BY_30, "Scopia", "sweethome3d.com (Scopia)", "cardboard"),
)

ATTRIBUTION_FILE = "ATTRIBUTION.md"


def file_name(model: RealModel) -> str:
    return f"{model.object_id:04d}_{model.name}.usdc"


def material_kind(material: dict[str, Any] | None, model: RealModel) -> dict[str, Any]:
    """The MTL's own colours, with the kind (and a glass's opacity) the model is made of."""
    out = dict(material or {"base_color": [0.8, 0.8, 0.8], "roughness": 0.5, "metallic": 0.0, "ior": 1.5})
    out["kind"] = model.material
    if model.material == "glass":
        out["opacity"] = model.opacity
        out["ior"] = 1.5
    return out


def library_frame(mesh) -> "np.ndarray":
    """The 4x4 that puts a model in the library's frame (`chocaff.mesh.revolve`): the centre of its base (the
    lowest 15% of its height, where no handle reaches) on the z axis, the base at z = 0, and a handle, if any,
    pointing along +x (the grasp placements keep the hand off +x)."""
    import numpy as np

    v = np.asarray(mesh.vertices, dtype=np.float64)
    z0, h = v[:, 2].min(), np.ptp(v[:, 2])
    low = v[v[:, 2] <= z0 + 0.15 * h]
    centre = (low[:, :2].min(axis=0) + low[:, :2].max(axis=0)) / 2
    xy = v[:, :2] - centre
    r = np.linalg.norm(xy, axis=1)
    base_r = float(np.linalg.norm(low[:, :2] - centre, axis=1).max())
    turn = 0.0
    far = int(np.argmax(r))
    body = np.median(r[v[:, 2] > z0 + 0.5 * h]) if (v[:, 2] > z0 + 0.5 * h).any() else base_r
    if r[far] > max(base_r, body) + 0.012:  # something reaches well beyond the body: a handle
        turn = -float(np.arctan2(xy[far, 1], xy[far, 0]))
    c, s = np.cos(turn), np.sin(turn)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    out[:3, 3] = out[:3, :3] @ -np.array([centre[0], centre[1], z0])
    return out


def attribution(models: tuple[RealModel, ...] = MODELS) -> str:
    """ATTRIBUTION.md: every imported model with its licence and author (CC-BY asks for exactly this)."""
    lines = ["# Attribution of the real models (ids 1000 and up)", "",
             "Imported from Debian's `sweethome3d-furniture` package by `python -m chocaff.commands.real_models`, scaled to "
             "their catalogue size and labelled by chocaff's labeller (the labels and USD files are chocaff's; "
             "the geometry and textures are the authors').", "",
             "| id | file | model | author | licence | library |", "|---|---|---|---|---|---|"]
    for m in models:
        lines.append(f"| {m.object_id} | {file_name(m)} | {m.obj.rsplit('/', 1)[-1]} | {m.author} | {m.licence} | "
                     f"{m.library}.sh3f ({m.source}) |")
    lines += ["", "CC-BY-3.0: https://creativecommons.org/licenses/by/3.0/ ; CC-BY-3.0-US: "
              "https://creativecommons.org/licenses/by/3.0/us/ ; CC0-1.0: "
              "https://creativecommons.org/publicdomain/zero/1.0/", ""]
    return "\n".join(lines)
