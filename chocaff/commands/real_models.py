"""Import the real models of `chocaff.mesh.real_models` into the library (a maintainer's one-off, not a subcommand).

    apt-get download sweethome3d-furniture && dpkg -x sweethome3d-furniture_*.deb DEB
    python -m chocaff.commands.real_models DEB/usr/share/sweethome3d/furniture cad_labels [ID ...]

Each model is labelled as `label-mesh --up y` would (`label_one`), scaled to its catalogue height, put in the
library's frame (`chocaff.mesh.real_models.library_frame`) and written as `<id>_<name>.usdc` with its maps beside
it; the index rows and ATTRIBUTION.md are rewritten. Then `chocaff build-grasps --objects 1000-1011 --add`.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

from chocaff.mesh.real_models import MODELS, RealModel, attribution, file_name, library_frame, material_kind


def import_model(model: RealModel, obj: Path, out: Path) -> tuple[dict[str, Any], list[Path]]:
    """Label one extracted model and write its USD (and maps) into `out`; returns its index row and files."""
    import numpy as np

    from chocaff.commands.label_mesh import label_one
    from chocaff.mesh.labelled import LabelledMesh
    from chocaff.mesh.usd_io import write_labelled_usd

    lm, method, loaded = label_one(obj, category=model.category, object_id=model.object_id, up="y", unit="m",
                                   overrides_path=None, params=None, scale_to_height=model.size_cm[2] / 100.0)
    mesh = lm.mesh.copy()
    frame = library_frame(mesh)
    mesh.apply_transform(frame)  # faces keep their order, so the labels stay theirs
    meta = dict(lm.meta)
    meta["conversion"] = {**meta.get("conversion", {}), "library_frame": np.round(frame, 9).tolist()}
    meta["material"] = material_kind(meta.get("material"), model)
    meta["licence"] = {"licence": model.licence, "author": model.author, "source": model.source,
                       "library": f"sweethome3d-furniture: {model.library}.sh3f", "file": model.obj}
    lm = LabelledMesh(mesh, lm.labels, lm.category, model.object_id, model.name, meta)
    usd = out / file_name(model)
    files = write_labelled_usd(usd, lm, source_name=f"{model.library}.sh3f:{model.obj}", source_sha256=loaded.sha256,
                               method=method)
    ext = np.asarray(lm.mesh.extents)
    row = {"id": model.object_id, "category": int(lm.category), "name": model.name, "kind": model.kind,
           "width": round(float(ext[0]), 6), "height": round(float(ext[2]), 6), "depth": round(float(ext[1]), 6),
           "file": usd.name, "material": meta["material"], "faces": int(len(lm.mesh.faces)),
           "licence": model.licence, "author": model.author}
    return row, files


def main(argv: list[str] | None = None) -> None:  # pragma: no cover - a maintainer's one-off
    import sys
    import tempfile

    from chocaff.commands.library import INDEX_FILE, _read_index
    from chocaff.mesh.real_models import ATTRIBUTION_FILE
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
