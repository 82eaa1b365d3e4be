"""The bundled container library: each of the 48 catalogue rows built into a mesh with construction labels.

Every mesh is a pure function of its row in `chocaff.mesh.catalogue` (no
randomness at all), so `chocaff build-library` rewrites byte-identical files and
the tests can regenerate the ground truth. Cups and glasses are surfaces of
revolution (`chocaff.mesh.revolve`), boxes closed prisms on an unfolded net
(`chocaff.mesh.boxnet`).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from chocaff._compat import moved
from chocaff.mesh.boxnet import box_mesh
from chocaff.mesh.catalogue import ContainerSpec, file_name, spec
from chocaff.mesh.labelled import LabelledMesh
from chocaff.mesh.revolve import cup_mesh, stem_mesh

#: Bumped whenever a change to the catalogue or a builder changes any generated mesh.
LIBRARY_VERSION = 2  # 2: the whole rim is graspable (labels only; meshes unchanged)

#: Vertex coordinates are rounded to this many decimals (metres): hides last-ulp
#: differences of trigonometric functions between CPUs, so files are byte-identical.
_DECIMALS = 8


@dataclass(frozen=True)
class GeneratedContainer:
    """One generated container: its mesh and the labels implied by its construction."""

    spec: ContainerSpec
    mesh: trimesh.Trimesh
    truth_labels: np.ndarray  # (n_faces,) uint8 in {1, 2}
    material: dict[str, Any]

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def file_name(self) -> str:
        return file_name(self.spec)

    def extents(self) -> tuple[float, float, float]:
        """(width x, depth y, height z) of the bounding box, metres."""
        e = self.mesh.vertices.max(axis=0) - self.mesh.vertices.min(axis=0)
        return float(e[0]), float(e[1]), float(e[2])

    def mesh_sha256(self) -> str:
        return mesh_sha256(self.mesh)

    def to_labelled_mesh(self, labels: np.ndarray | None = None) -> LabelledMesh:
        """As a LabelledMesh (construction labels unless `labels` is given), material in meta."""
        return LabelledMesh(
            mesh=self.mesh,
            labels=self.truth_labels if labels is None else labels,
            category=self.spec.category,
            object_id=self.spec.object_id,
            name=self.spec.name,
            meta={"material": dict(self.material)},
        )


def mesh_sha256(mesh: trimesh.Trimesh) -> str:
    """sha256 of the mesh bytes: float64 vertices then int64 faces, little-endian, C order."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    return h.hexdigest()


def generate(object_id: int) -> GeneratedContainer:
    """Build container `object_id` (0..47): mesh, construction labels and material."""
    s = spec(object_id)
    if s.shape in ("box", "gable"):
        vertices, faces, labels, uv = box_mesh(s)
    elif s.shape == "cup":
        vertices, faces, labels = cup_mesh(s)
        uv = None
    else:
        vertices, faces, labels = stem_mesh(s)
        uv = None
    vertices = np.round(vertices, _DECIMALS) + 0.0  # + 0.0 turns -0.0 into 0.0
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces.astype(np.int64), process=False)
    if uv is not None:
        mesh.visual = trimesh.visual.TextureVisuals(uv=np.round(uv, 7) + 0.0)
    return GeneratedContainer(spec=s, mesh=mesh, truth_labels=labels.astype(np.uint8), material=s.material())


# 0.2 kept the catalogue and the builders here: their names answer for one release, with a warning.
__getattr__ = moved(__name__, "chocaff.mesh.catalogue", "chocaff.mesh.revolve", "chocaff.mesh.boxnet")
