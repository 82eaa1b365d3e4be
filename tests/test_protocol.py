"""Split protocols: the CHOC-AFF counts, the bundled default, and every validation rule."""

from __future__ import annotations

from pathlib import Path

import pytest

from chocaff.core.errors import ChocaffError
from chocaff.dataset.protocol import read_protocol

CHOC_TRAIN = [0, 3, 5, 6, 7, 8, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 22, 24, 25, 26, 27, 28, 29, 30,
              31, 34, 35, 36, 38, 39, 40, 41, 42, 43, 44, 47]


def write(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_choc_aff_counts_and_ids():
    p = read_protocol("choc_aff")
    assert p.splits == ("training", "validation", "test_background", "test_instances")
    counts = p.counts(range(48), range(30), images_per_pair=96)
    assert counts == {"training": 89_856, "validation": 17_280, "test_background": 13_824,
                      "test_instances": 17_280, "dropped": 0}
    res = p.resolve(range(48), range(30))
    assert sorted({o for o, _ in res["training"]}) == CHOC_TRAIN
    assert sorted({o for o, _ in res["test_background"]}) == CHOC_TRAIN
    assert sorted({o for o, _ in res["validation"]}) == [1, 4, 21, 23, 33, 46]
    assert sorted({o for o, _ in res["test_instances"]}) == [2, 10, 11, 32, 37, 45]
    assert sorted({b for _, b in res["test_background"]}) == ["000001.png", "000005.png", "000009.png", "000027.png"]
    assert len({b for _, b in res["training"]}) == 26
    assert p.assign(29, "000016.png") == "training"
    assert p.assign(29, "000009.png") == "test_background"
    assert p.assign(4, "000009.png") == "validation"
    assert p.assign(10, 0) == "test_instances"


def test_default_protocol_bundled_backgrounds():
    """The 39 bundled backgrounds: every view of three panoramas held out; each object sees
    backgrounds_per_object of its split's backgrounds, drawn per (split, object), never across a hold-out."""
    from chocaff.core.assets import backgrounds_dir

    p = read_protocol("default")
    bgs = sorted(f.name for f in backgrounds_dir().iterdir() if f.suffix in (".png", ".jpg"))
    assert len(bgs) == 39
    held = ["000016.jpg", "000017.jpg", "000029.jpg", "000036.jpg", "000042.jpg", "000047.jpg"]
    res = p.resolve(range(48), bgs)
    assert {b for _, b in res["test_background"]} <= set(held)
    assert not {b for _, b in res["training"]} & set(held)
    assert sorted({o for o, _ in res["training"]}) == CHOC_TRAIN
    assert sorted({o for o, _ in res["test_instances"]}) == [2, 10, 11, 32, 37, 45]
    per = {"training": 5, "validation": 4, "test_background": 2, "test_instances": 4}
    for split, k in per.items():
        objs = {o for o, _ in res[split]}
        for o in objs:
            assert sum(1 for oo, _ in res[split] if oo == o) == k, (split, o)
    # the draws spread the objects over (almost) every background, and a second resolve gives the same pairs
    assert len({b for _, b in res["training"]}) >= 28
    assert p.resolve(range(48), bgs) == res
    # the same views of one panorama are held out together (the JSON names the panorama)
    import json
    source = {b: json.loads((backgrounds_dir() / b).with_suffix(".json").read_text()).get("source", "") for b in bgs}
    for b in held:
        pano = source[b].split(" panorama")[0]
        assert all(x in held for x in bgs if source[x].split(" panorama")[0] == pano), pano


def test_backgrounds_per_object_thins_without_moving_frames(tmp_path):
    f = write(tmp_path, """
name = "thin"
[[split]]
name = "training"
objects = "rest"
backgrounds = "rest"
backgrounds_per_object = 3
[[split]]
name = "test_background"
objects = { same_as = "training" }
backgrounds = [0, 1]
""")
    p = read_protocol(f)
    bgs = [f"{i:06d}.png" for i in range(12)]
    pairs = p.pairs(range(5), bgs)
    full = [(o, b, p.assign(o, b)) for o in range(5) for b in bgs]
    assert set(pairs) <= set(full)  # a subset: no frame changes split
    for o in range(5):
        mine = [(b, s) for oo, b, s in pairs if oo == o]
        assert sum(s == "training" for _, s in mine) == 3
        assert {b for b, s in mine if s == "test_background"} == {"000000.png", "000001.png"}  # 2 <= no limit
    assert len({b for _, b, s in pairs if s == "training"}) > 3  # objects differ in their draws
    with pytest.raises(ChocaffError, match="backgrounds_per_object must be a whole number"):
        read_protocol(write(tmp_path, open(f).read().replace("= 3", "= 0"), "bad.toml"))


def test_load_by_path_and_missing(tmp_path):
    with pytest.raises(ChocaffError, match="protocol file not found"):
        read_protocol(tmp_path / "nope.toml")
    bad = write(tmp_path, "name = [", "bad.toml")
    with pytest.raises(ChocaffError, match="bad.toml: malformed protocol file"):
        read_protocol(bad)


def test_test_instance_object_in_training_is_rejected(tmp_path):
    f = write(tmp_path, """
[[split]]
name = "training"
objects = [1, 2, 3]
backgrounds = "all"
[[split]]
name = "test_instances"
objects = [3, 4]
backgrounds = ["000007.png"]
""")
    with pytest.raises(ChocaffError) as e:
        read_protocol(f)
    msg = str(e.value)
    assert "p.toml" in msg and "test_instances objects 3" in msg and "training" in msg


def test_test_instance_object_in_validation_is_rejected(tmp_path):
    f = write(tmp_path, """
[[split]]
name = "validation"
objects = "all"
backgrounds = ["a.png"]
[[split]]
name = "test_instances"
objects = [9]
backgrounds = ["b.png"]
""")
    with pytest.raises(ChocaffError, match="test_instances objects 9 .* also appear in validation"):
        read_protocol(f)


def test_test_background_in_training_is_rejected(tmp_path):
    f = write(tmp_path, """
[universe]
objects = [0, 1]
backgrounds = { count = 3 }
[[split]]
name = "training"
objects = [0]
backgrounds = "all"
[[split]]
name = "test_background"
objects = [1]
backgrounds = [2]
[[drop]]
objects = [1]
backgrounds = [0, 1]
""")
    # object 0 on 000002.png is in training, object 1 on 000002.png in test_background: same background
    with pytest.raises(ChocaffError, match=r"test_background backgrounds 000002.png .* also appear in training"):
        read_protocol(f)


def test_uncovered_and_doubly_covered_frames(tmp_path):
    gap = write(tmp_path, """
[universe]
objects = [0, 1, 2]
backgrounds = [0]
[[split]]
name = "training"
objects = [0, 1]
backgrounds = "all"
""", "gap.toml")
    with pytest.raises(ChocaffError, match=r"gap.toml: 1 frames are in no split and not dropped \(objects 2;"):
        read_protocol(gap)
    both = write(tmp_path, """
[[split]]
name = "training"
objects = [0, 1]
backgrounds = "all"
[[split]]
name = "validation"
objects = [1, 2]
backgrounds = "all"
""", "both.toml")
    with pytest.raises(ChocaffError, match="more than one split .*object 1 "):
        read_protocol(both)


def test_explicit_drop_covers_gap(tmp_path):
    f = write(tmp_path, """
[universe]
objects = [0, 1, 2]
backgrounds = [0, 1]
[[split]]
name = "training"
objects = [0, 1]
backgrounds = "all"
[[drop]]
objects = [2]
reason = "broken mesh"
""")
    p = read_protocol(f)
    assert p.assign(2, 0) is None
    assert p.counts([0, 1, 2], [0, 1]) == {"training": 4, "dropped": 2}


def test_validate_concrete_universe_names_ids(tmp_path):
    f = write(tmp_path, """
[[split]]
name = "training"
objects = [0, 1]
backgrounds = "all"
""")
    p = read_protocol(f)
    p.validate([0, 1], ["x.png"])
    with pytest.raises(ChocaffError, match=r"objects 5, 7;"):
        p.validate([0, 1, 5, 7], ["x.png"])
    with pytest.raises(ChocaffError, match="in no split"):
        p.assign(5, "x.png")


def test_categories_and_seeded_fraction(tmp_path):
    f = write(tmp_path, """
[[split]]
name = "training"
objects = "rest"
backgrounds = "all"
[[split]]
name = "validation"
objects = { fraction = 0.25, seed = 3, categories = ["box"] }
backgrounds = "all"
[[split]]
name = "test_instances"
objects = { fraction = 0.25, seed = 3, offset = 0.25, categories = ["box"] }
backgrounds = "all"
""")
    p = read_protocol(f)
    cats = {i: ("box" if i % 3 == 0 else "stem") for i in range(300)}
    res = p.resolve(cats, ["a.png"])
    val = {o for o, _ in res["validation"]}
    test = {o for o, _ in res["test_instances"]}
    assert val and test and not (val & test)
    assert all(cats[o] == "box" for o in val | test)
    assert 0.15 < len(val) / 100 < 0.35 and 0.15 < len(test) / 100 < 0.35
    assert len(res["training"]) == 300 - len(val) - len(test)
    # deterministic and independent of the universe
    assert {o for o, _ in read_protocol(f).resolve(cats, ["a.png"])["validation"]} == val
    small = {o: cats[o] for o in range(0, 60)}
    assert {o for o, _ in p.resolve(small, ["a.png"])["validation"]} == {o for o in val if o < 60}
    with pytest.raises(ChocaffError, match="selects by category"):
        p.assign(3, "a.png")


def test_bad_selectors_and_same_as(tmp_path):
    cases = {
        'objects = "some"': "expected a list, 'all', 'rest'",
        'objects = { fraction = 2.0 }': "fraction must be a number",
        'objects = { same_as = "nope" }': "same_as unknown split 'nope'",
        'objects = ["a"]': "expected a list of integer ids",
        'objects = { categories = ["bottle"] }': "unknown category",
    }
    for line, msg in cases.items():
        f = write(tmp_path, f'[[split]]\nname = "training"\n{line}\nbackgrounds = "all"\n')
        with pytest.raises(ChocaffError, match=msg):
            read_protocol(f)
    f = write(tmp_path, '[[split]]\nname = "x"\nrole = "holdout"\nobjects = "all"\nbackgrounds = "all"\n')
    with pytest.raises(ChocaffError, match="unknown role"):
        read_protocol(f)
    f = write(tmp_path, 'name = "x"\n')
    with pytest.raises(ChocaffError, match=r"p.toml: no \[\[split\]\] tables"):
        read_protocol(f)


def test_readme_example_protocol_loads(tmp_path):
    import re

    from chocaff.core.assets import manifests_dir

    text = (manifests_dir() / "README.md").read_text()
    example = re.search(r"```toml\n(.*?)```", text, re.S).group(1)
    p = read_protocol(write(tmp_path, example))
    res = p.resolve(range(48), range(30))
    val, test = {o for o, _ in res["validation"]}, {o for o, _ in res["test_instances"]}
    assert val and test and not val & test
    assert {o for o, _ in res["dropped"]} == {7}
    assert not {b for _, b in res["training"]} & {"000001.png", "000005.png"}
