"""The EfficientNet-Lite0 encoder: ImageNet weights from the installed wheel, checked, and really ImageNet's.

Oracles: the known ImageNet class of two CC0 photos (tests/data/imagenet, 285 Egyptian cat, 967 espresso)
predicted by timm's own efficientnet_lite0 classifier; timm's feature_info for the stage channels and
strides; hashlib for the sha256 the run records.
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
timm = pytest.importorskip("timm")

from chocaff.acanet.augment import normalise, resize
from chocaff.acanet.encoders import LITE0_SHA256, lite0_weights_file, read_lite0_imagenet
from chocaff.acanet.models import ACANet, RN18U
from chocaff.core.errors import ChocaffError
from chocaff.core.images import read_image

pytestmark = pytest.mark.train
PHOTOS = Path(__file__).parent / "data" / "imagenet"
KNOWN = {"chelsea.jpg": 285, "coffee.jpg": 967}  # ImageNet-1k: Egyptian cat, espresso


def _batch(name: str, side: int = 160) -> "torch.Tensor":
    rgb = read_image(PHOTOS / name, mode="rgb")
    return torch.from_numpy(normalise(resize(rgb, (side, side), nearest=False)))[None]


@pytest.fixture(scope="module")
def classifier() -> "torch.nn.Module":
    """timm's own ImageNet classifier carrying the weights chocaff reads from the wheel."""
    net = timm.create_model("efficientnet_lite0", pretrained=False)
    net.load_state_dict(read_lite0_imagenet())  # strict: every name and shape of timm's network
    return net.eval()


@pytest.mark.parametrize("photo", sorted(KNOWN))
def test_wheel_weights_classify_photos_with_their_imagenet_class(classifier, photo: str) -> None:
    with torch.inference_mode():
        probs = classifier(_batch(photo)).softmax(1)[0]
    assert int(probs.argmax()) == KNOWN[photo] and float(probs.max()) > 0.5


def test_the_encoder_is_that_network_cut_at_timms_feature_stages(classifier) -> None:
    net = ACANet(pretrained=True, encoder="efficientnet-lite0").eval()
    enc = net.encoder
    assert enc.pretrained_loaded and enc.weights_sha256 == LITE0_SHA256
    x = _batch("chelsea.jpg")
    with torch.inference_mode():
        feats = enc(x)
        ref = classifier.blocks(classifier.bn1(classifier.conv_stem(x)))
    info = timm.create_model("efficientnet_lite0", features_only=True).feature_info
    assert tuple(f.shape[1] for f in feats) == tuple(info.channels()) == enc.channels
    assert [x.shape[-1] // f.shape[-1] for f in feats] == list(info.reduction())
    assert torch.allclose(feats[-1], ref, atol=1e-5)
    # ACANet's decoder on these skips (ACANET.md: up(l4)+l3, then +l2, +l1, +l0), thesis widths otherwise
    c0, c1, c2, c3, c4 = info.channels()
    assert net.aff_start.a[0][0].in_channels == c4 + c3 and net.aff_start.b[0][0].in_channels == 256 + c2
    assert net.obj_tail.a[0][0].in_channels == 128 + c1 and net.arm_tail.b[0][0].in_channels == 64 + c0
    assert net.aff_tail.a[0][0].in_channels == 128 + c1 and net.aff_tail.head.out_channels == 4
    out = net(torch.zeros(1, 3, 64, 96))
    assert out["affordance"].shape == (1, 4, 64, 96) and out["arm"].shape == (1, 1, 64, 96)


def test_missing_or_altered_weights_are_one_line(tmp_path: Path, monkeypatch) -> None:
    real = lite0_weights_file()
    assert hashlib.sha256(real.read_bytes()).hexdigest() == LITE0_SHA256
    bad = tmp_path / real.name
    shutil.copy(real, bad)
    with bad.open("r+b") as f:  # one flipped byte deep in a tensor
        f.seek(10_000_000)
        b = f.read(1)
        f.seek(10_000_000)
        f.write(bytes([b[0] ^ 1]))
    for path, word in ((bad, "altered"), (tmp_path / "gone.pth", "missing")):
        with pytest.raises(ChocaffError, match=word) as info:
            read_lite0_imagenet(path)
        assert str(path) in str(info.value) and "\n" not in str(info.value)
    import importlib.util

    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None)
    with pytest.raises(ChocaffError, match=r"not installed .*pip install 'chocaff\[train\]'"):
        ACANet(pretrained=True, encoder="efficientnet-lite0")


def test_frozen_stages_keep_weights_and_statistics_while_training() -> None:
    torch.manual_seed(0)
    net = RN18U(pretrained=True, encoder="efficientnet-lite0")
    net.encoder.freeze(3)
    before = {k: v.clone() for k, v in net.encoder.state_dict().items()}
    opt = torch.optim.SGD([p for p in net.parameters() if p.requires_grad], lr=0.1)
    net.train()
    assert not net.encoder.l2.training and net.encoder.l3.training
    for _ in range(2):
        loss = net(torch.randn(2, 3, 64, 64))["affordance"].logsumexp(1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = net.encoder.state_dict()
    frozen = [k for k in before if k.split(".")[0] in ("l0", "l1", "l2")]
    trained = [k for k in before if k.split(".")[0] in ("l3", "l4") and "running_mean" in k]
    assert frozen and all(torch.equal(before[k], after[k]) for k in frozen)  # running stats included
    assert trained and any(not torch.equal(before[k], after[k]) for k in trained)
    assert np.isfinite(loss.item())
