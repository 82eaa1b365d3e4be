"""The typed records' own checks: fixed-length float tuples, category parsing, renderer structural types.

These are the fixes the type checker (mypy in .ci/run) asked for; each is specified here by what it does at run
time, so it holds without mypy too.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from chocaff.core.classes import Category
from chocaff.core.vectors import vec2, vec3, vec4


def test_vectors_are_plain_floats_of_their_length():
    v = vec3(np.array([1, 2, 3], dtype=np.int64))
    assert v == (1.0, 2.0, 3.0) and all(type(x) is float for x in v)
    assert vec2([0.5, np.float32(0.25)]) == (0.5, 0.25)
    assert vec4(x for x in (1.0, 0.0, 0.0, 0.0)) == (1.0, 0.0, 0.0, 0.0)
    assert vec3(np.array([0.1, 0.2, 0.3]))[1] == 0.2  # the same float64, not rounded through float32
    for bad in ([1.0, 2.0], [1.0, 2.0, 3.0, 4.0]):  # a 4-vector where a direction belongs fails where it is made
        with pytest.raises(ValueError):
            vec3(bad)


@pytest.mark.parametrize("value", [None, [1], {"id": 1}, "cup"])
def test_category_parse_raises_value_error_for_anything_else(value):
    # callers turn its ValueError into a one-line error naming the file; None used to raise TypeError (a traceback)
    with pytest.raises(ValueError, match="unknown category"):
        Category.parse(value)


def test_category_parse_accepts_names_ids_and_categories():
    assert Category.parse("stem") is Category.STEM
    assert Category.parse(" Box ") is Category.BOX
    assert Category.parse("1") is Category.NONSTEM
    assert Category.parse(np.int64(2)) is Category.STEM
    assert Category.parse(Category.BOX) is Category.BOX


def test_render_result_need_names_an_output_not_asked_for():
    from renderers.errors import RendererError
    from renderers.label_renderer import RenderResult

    labels = np.zeros((2, 3), np.uint8)
    result = RenderResult(labels=labels, depth=None, instance=None)
    assert result.need("labels") is labels
    with pytest.raises(RendererError, match="'depth'"):
        result.need("depth")


def test_labelled_mesh_matches_the_renderers_read_only_protocol():
    from chocaff.mesh.labelled import LabelledMesh
    from renderers.types import LabelledGeometry

    box = trimesh.creation.box()
    lm = LabelledMesh(box, np.ones(len(box.faces), np.uint8), Category.BOX)
    assert isinstance(lm, LabelledGeometry)  # a frozen record: the protocol's members are read-only properties
    assert not isinstance(box, LabelledGeometry)
