"""Real containers for the library: redistributable OBJ + MTL models from Sweet Home 3D's furniture libraries,
labelled by chocaff's own labeller (a maintainer's tool, and the table of what was imported).

Why these: CHOC's objects are everyday things (a white ceramic mug, a printed cereal box, a clear tumbler),
and the procedural stand-ins of `chocaff.mesh.library` look like toys beside them. Debian's
`sweethome3d-furniture` package ships zipped furniture libraries (`.sh3f`) whose models are CC0 (Blend Swap
CC-0) or CC-BY 3.0 (Blend Swap CC-BY, Kator Legaz, Scopia), each with its author, sized in centimetres by the
library's catalogue. Each row below names one model, the size the catalogue gives it (the model is scaled
uniformly to that height, so it stands at its real size), its CHOC category, its licence and author. Ids
start at `chocaff.mesh.label_library.OWN_ID_BASE` (1000): CHOC's 48 ids and categories stay the CHOC-AFF
protocol's (`manifests/choc_aff.toml`).

Run: ``apt-get download sweethome3d-furniture && dpkg -x sweethome3d-furniture_*.deb DEB`` then
``python -m chocaff.mesh.real_models DEB/usr/share/sweethome3d/furniture cad_labels``: unzips each library,
labels each model (`chocaff.commands.label_mesh.label_one`, as `label-mesh --up y` would: the models are y
up) and writes `<id>_<name>.usdc` with its texture maps beside it, the rows of `object_datastructure.json`
and `ATTRIBUTION.md`. `chocaff build-grasps --objects 1000-1011 --add` then fits their grasps.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


def import_model(model: RealModel, obj: Path, out: Path) -> tuple[dict[str, Any], list[Path]]:
    """Label one extracted model and write its USD (and maps) into `out`; returns its index row and files."""
    import numpy as np

    from chocaff.commands.label_mesh import label_one
    from chocaff.mesh.labelled import LabelledMesh
    from chocaff.mesh.usd_io import write_labelled_usd

    lm, method, loaded = label_one(obj, category=model.category, object_id=model.object_id, up="y", unit="m",
                                   overrides_path=None, params=None, scale_to_height=model.size_cm[2] / 100.0)
    meta = dict(lm.meta)
    meta["material"] = material_kind(meta.get("material"), model)
    meta["licence"] = {"licence": model.licence, "author": model.author, "source": model.source,
                       "library": f"sweethome3d-furniture: {model.library}.sh3f", "file": model.obj}
    lm = LabelledMesh(lm.mesh, lm.labels, lm.category, model.object_id, model.name, meta)
    usd = out / file_name(model)
    files = write_labelled_usd(usd, lm, source_name=f"{model.library}.sh3f:{model.obj}", source_sha256=loaded.sha256,
                               method=method)
    ext = np.asarray(lm.mesh.extents)
    row = {"id": model.object_id, "category": int(lm.category), "name": model.name, "kind": model.kind,
           "width": round(float(ext[0]), 6), "height": round(float(ext[2]), 6), "depth": round(float(ext[1]), 6),
           "file": usd.name, "material": meta["material"], "faces": int(len(lm.mesh.faces)),
           "licence": model.licence, "author": model.author}
    return row, files


def attribution(models: tuple[RealModel, ...] = MODELS) -> str:
    """ATTRIBUTION.md: every imported model with its licence and author (CC-BY asks for exactly this)."""
    lines = ["# Attribution of the real models (ids 1000 and up)", "",
             "Imported from Debian's `sweethome3d-furniture` package by `python -m chocaff.mesh.real_models`, scaled to "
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


def main(argv: list[str] | None = None) -> None:  # pragma: no cover - a maintainer's one-off
    import sys
    import tempfile

    from chocaff.commands.library import INDEX_FILE, _read_index
    from chocaff.core.atomic import write_json, write_text
    from chocaff.core.errors import ChocaffError

    args = list(sys.argv[1:] if argv is None else argv)
    furniture, out = Path(args[0]), Path(args[1])
    only = {int(a) for a in args[2:]}
    index = _read_index(out / INDEX_FILE)
    with tempfile.TemporaryDirectory() as tmp:
        for model in MODELS:
            if only and model.object_id not in only:
                continue
            folder = Path(tmp) / model.library
            if not folder.is_dir():
                with zipfile.ZipFile(furniture / f"{model.library}.sh3f") as z:
                    z.extractall(folder)
            try:
                row, files = import_model(model, folder / model.obj, out)
            except ChocaffError as exc:
                print(f"{model.object_id} {model.name}: skipped ({exc})")
                continue
            index[model.object_id] = row
            print(f"{model.object_id} {model.name}: {row['faces']} faces, {', '.join(f.name for f in files)}")
    write_json(out / INDEX_FILE, {"objects": [index[k] for k in sorted(index)]})
    write_text(out / ATTRIBUTION_FILE, attribution())


if __name__ == "__main__":  # pragma: no cover
    main()
