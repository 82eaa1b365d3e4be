"""AffordanceDataset: the thesis pipeline, the full-frame mode and the joint transform hook."""

from __future__ import annotations

import numpy as np
import pytest

from _dataset_factory import H, W, build_dataset
from chocaff.core.errors import ChocaffError
from chocaff.dataset.reader import open_dataset

torch = pytest.importorskip("torch")

from chocaff.acanet.data import AffordanceDataset


@pytest.fixture()
def root(tmp_path):
    build_dataset(tmp_path / "ds")
    return tmp_path / "ds"


def test_full_frame_returns_the_files_unchanged(root):
    ds = open_dataset(root)
    data = AffordanceDataset(root, "training", full_frame=True)
    for i, r in enumerate(ds.records("training")):
        item = data[i]
        assert item["image"].dtype == torch.uint8 and tuple(item["image"].shape) == (3, H, W)
        np.testing.assert_array_equal(item["image"].permute(1, 2, 0).numpy(), ds.read(r, "rgb"))
        assert item["label"].dtype == torch.int64
        np.testing.assert_array_equal(item["label"].numpy(), ds.read(r, "label"))


def test_transform_is_applied_jointly(root):
    ds = open_dataset(root)
    seen = []

    def flip(rgb, label):
        seen.append((rgb.shape, label.shape))
        return rgb[:, ::-1], label[:, ::-1]

    data = AffordanceDataset(root, "training", full_frame=True, transform=flip)
    r = ds.records("training")[0]
    item = data[0]
    assert seen == [((H, W, 3), (H, W))]
    np.testing.assert_array_equal(item["image"].permute(1, 2, 0).numpy(), ds.read(r, "rgb")[:, ::-1])
    np.testing.assert_array_equal(item["label"].numpy(), ds.read(r, "label")[:, ::-1])

    # thesis mode: the hook sees the network-size crop, before normalisation
    thesis = AffordanceDataset(root, "training", size=16, crop=32, transform=flip)
    seen.clear()
    plain = AffordanceDataset(root, "training", size=16, crop=32)[0]
    item = thesis[0]
    assert seen == [((16, 16, 3), (16, 16))]
    np.testing.assert_array_equal(item["label"].numpy(), plain["label"].numpy()[:, ::-1])
    np.testing.assert_allclose(item["image"].numpy(), plain["image"].numpy()[:, :, ::-1])


def test_tensor_outputs_of_the_transform_pass_through(root):
    def to_tensors(rgb, label):
        return torch.zeros(1, 2, 3), torch.ones(2, 3, dtype=torch.int64)

    item = AffordanceDataset(root, "training", full_frame=True, transform=to_tensors)[0]
    assert tuple(item["image"].shape) == (1, 2, 3) and int(item["label"].sum()) == 6


def test_thesis_mode_needs_a_size(root):
    with pytest.raises(ChocaffError, match="size"):
        AffordanceDataset(root, "training")
