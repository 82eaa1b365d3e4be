"""ACANet / RN18-U architecture (ACANET.md): sizes, parameter counts, fusion wiring, initialisation, loss."""

from __future__ import annotations

import math
import warnings

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")

from chocaff.acanet.loss import LossWeights, acanet_loss, dice_loss, mask_targets
from chocaff.acanet.models import ACANet, RN18U, build_model, count_parameters, imagenet_weights_file

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def acanet() -> ACANet:
    torch.manual_seed(0)
    return ACANet().eval()


@pytest.fixture(scope="module")
def rn18u() -> RN18U:
    torch.manual_seed(0)
    return RN18U().eval()


def test_parameter_counts_match_the_reference(acanet: ACANet, rn18u: RN18U) -> None:
    # PyTorch counts, ResNet-18's classifier excluded (it is never built).
    assert count_parameters(acanet) == 20_834_310 and round(count_parameters(acanet) / 1e6, 2) == 20.83
    assert count_parameters(rn18u) == 14_329_636
    # The thesis figures come from the deployed graph, every BatchNorm folded into its conv:
    # ACANet 20.82 M and RN18-U 14.32 M (ACANET.md quotes 14.32 M for RN18-U).
    assert count_parameters(acanet, fold_batchnorm=True) == 20_823_302
    assert round(count_parameters(acanet, fold_batchnorm=True) / 1e6, 2) == 20.82
    assert count_parameters(rn18u, fold_batchnorm=True) == 14_322_852
    assert round(count_parameters(rn18u, fold_batchnorm=True) / 1e6, 2) == 14.32
    assert not any("fc" in n for n, _ in acanet.named_parameters())


@pytest.mark.parametrize("hw", [(64, 64), (64, 96), (160, 128)])
def test_outputs_are_full_resolution_logits(acanet: ACANet, rn18u: RN18U, hw: tuple[int, int]) -> None:
    x = torch.randn(2, 3, *hw)
    with torch.no_grad():
        a = acanet(x)
        r = rn18u(x)
    assert {k: tuple(v.shape) for k, v in a.items()} == {
        "affordance": (2, 4, *hw), "object": (2, 1, *hw), "arm": (2, 1, *hw)}
    assert tuple(r["affordance"].shape) == (2, 4, *hw) and set(r) == {"affordance"}


def test_input_must_be_a_multiple_of_32(acanet: ACANet) -> None:
    with pytest.raises(ValueError, match="multiples of 32"):
        acanet(torch.randn(1, 3, 48, 64))
    with pytest.raises(ValueError):
        build_model("deeplab")


def test_object_and_arm_masks_gate_the_affordance_branch() -> None:
    """x' = x + P1(x)*mh + P2(x)*mo: the masks reach the affordance output only through P1/P2."""
    torch.manual_seed(1)
    net = ACANet().eval()
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        base = net(x)
        net.obj_tail.head.bias += 3.0  # change the object mask only
        moved = net(x)
        assert not torch.allclose(base["affordance"], moved["affordance"])
        assert torch.equal(base["arm"], moved["arm"])
        for p in (net.p1, net.p2):
            p.weight.zero_()
            p.bias.zero_()
        gated = net(x)
        net.obj_tail.head.bias -= 3.0
        net.arm_tail.head.bias += 3.0
        assert torch.allclose(gated["affordance"], net(x)["affordance"])


def test_initialisation_rules(acanet: ACANet) -> None:
    conv = acanet.aff_start.a[0][0]  # a decoder conv: Kaiming-uniform fan_in/relu, std sqrt(2/fan_in)
    fan_in = conv.weight[0].numel()
    assert conv.weight.std().item() == pytest.approx(math.sqrt(2 / fan_in), rel=0.02)
    assert torch.count_nonzero(conv.bias) == 0
    bn = acanet.aff_start.a[0][1]
    assert torch.all(bn.weight == 1) and torch.all(bn.bias == 0)
    for head in (acanet.aff_tail.head, acanet.obj_tail.head, acanet.arm_tail.head):  # Xavier-uniform
        w = head.weight
        bound = math.sqrt(6 / (w[0].numel() + w.shape[0] * w[0, 0].numel()))
        assert w.abs().max().item() <= bound
        assert torch.count_nonzero(head.bias) == 0
    aff = acanet.aff_tail.head.weight  # 16 -> 4, 3x3: fan_in 144, fan_out 36
    assert aff.std().item() == pytest.approx(math.sqrt(6 / (144 + 36)) / math.sqrt(3), rel=0.06)


def test_pretrained_comes_only_from_the_local_cache(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "empty"))
    with pytest.warns(UserWarning, match="not found in the torch cache"):
        net = RN18U(pretrained=True)
    assert not net.encoder.pretrained_loaded
    # a cache holding the file is used as-is (here: a saved random ResNet-18 in the expected place)
    from torchvision.models import resnet18

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "home"))
    ref = resnet18(weights=None)
    path = imagenet_weights_file()
    assert str(path).startswith(str(tmp_path / "home"))
    path.parent.mkdir(parents=True)
    torch.save(ref.state_dict(), path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        net = RN18U(pretrained=True)
    assert net.encoder.pretrained_loaded
    assert torch.equal(net.encoder.l4[1].conv2.weight, ref.layer4[1].conv2.weight)


# ---- loss on toy tensors, values computed by hand ---------------------------------------------

def test_dice_on_uniform_probabilities() -> None:
    # softmax of zero logits = 0.25 everywhere; each class owns one pixel of a 2x2 image:
    # per class 1 - 2*0.25 / (4*0.25 + 1) = 0.75; averaged over classes 0.75; summed over 2 images 1.5.
    labels = torch.tensor([[[0, 1], [2, 3]]] * 2)
    logits = torch.zeros(2, 4, 2, 2)
    assert dice_loss(logits, labels).item() == pytest.approx(1.5, abs=1e-6)
    total, parts = acanet_loss({"affordance": logits, "object": torch.zeros(2, 1, 2, 2),
                                "arm": torch.zeros(2, 1, 2, 2)}, labels)
    assert total.item() == pytest.approx(1.5 + 2 * math.log(2), abs=1e-6)
    assert parts["bce_object"] == pytest.approx(math.log(2), abs=1e-6)


def test_dice_counts_absent_classes_as_one() -> None:
    # all pixels graspable and predicted so with certainty: graspable 0, the three absent classes
    # 1 - 0/(0 + eps) = 1 each (eps only in the denominator): mean 0.75.
    labels = torch.ones(1, 2, 2, dtype=torch.long)
    logits = torch.full((1, 4, 2, 2), -50.0)
    logits[:, 1] = 50.0
    assert dice_loss(logits, labels).item() == pytest.approx(0.75, abs=1e-6)


def test_loss_weights_and_mask_targets() -> None:
    labels = torch.tensor([[[0, 1], [2, 3]]])
    obj, arm = mask_targets(labels)
    assert obj.flatten().tolist() == [0, 1, 1, 0] and arm.flatten().tolist() == [0, 0, 0, 1]
    outputs = {"affordance": torch.zeros(1, 4, 2, 2), "object": torch.full((1, 1, 2, 2), 2.0),
               "arm": torch.full((1, 1, 2, 2), 2.0)}
    # BCE(logit 2): target 1 -> log(1+e^-2), target 0 -> log(1+e^2)
    pos, neg = math.log1p(math.exp(-2)), math.log1p(math.exp(2))
    bce_obj = (2 * pos + 2 * neg) / 4
    bce_arm = (pos + 3 * neg) / 4
    total, parts = acanet_loss(outputs, labels, LossWeights(dice=1.0, object=2.0, arm=0.5))
    assert parts["bce_object"] == pytest.approx(bce_obj, abs=1e-6)
    assert parts["bce_arm"] == pytest.approx(bce_arm, abs=1e-6)
    assert total.item() == pytest.approx(0.75 + 2 * bce_obj + 0.5 * bce_arm, abs=1e-5)
    # RN18-U has no auxiliary outputs: Dice only
    total, parts = acanet_loss({"affordance": outputs["affordance"]}, labels)
    assert total.item() == pytest.approx(0.75, abs=1e-6) and set(parts) == {"dice", "total"}
