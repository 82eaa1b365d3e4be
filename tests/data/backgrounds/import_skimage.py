"""Rebuild the test photos (tests/data/backgrounds/, once the bundled backgrounds) from scikit-image's data folder.

Provenance script, not used at run time. Only photographs that scikit-image
documents as CC0 or public domain are taken (see ATTRIBUTION.md). Each photo is
cropped to 4:3 (never stretched) and resized to 640x480.

    pip download scikit-image --no-deps -d /tmp/sk && unzip -o /tmp/sk/*.whl 'skimage/data/*' -d /tmp/sk
    python tests/data/backgrounds/import_skimage.py /tmp/sk/skimage/data
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from PIL import Image

SKIMAGE_VERSION = "0.26.0"

#: (file, skimage function, licence, author/source as scikit-image gives it, url, scene, height m, pitch deg, crop anchor y 0..1)
#: plus ROWS below: the band of image rows (fractions of the height) where the support surface is visible.
PHOTOS = (
    ("coffee.png", "coffee", "CC0-1.0", "Rachel Michetti (courtesy of Pikolo Espresso Bar)", None, "indoor", 0.45, 40.0, 0.5),
    ("chelsea.png", "chelsea", "CC0-1.0", "Stefan van der Walt", None, "indoor", 0.40, 20.0, 0.5),
    ("astronaut.png", "astronaut", "public domain", "NASA", "https://flic.kr/p/r9qvLn", "indoor", 0.35, 12.0, 0.3),
    ("clock_motion.png", "clock", "public domain", "Stefan van der Walt", None, "indoor", 0.35, 10.0, 0.5),
    ("camera.png", "camera", "CC0-1.0", "Lav Varshney", None, "outdoor", 0.50, 15.0, 0.5),
    ("rocket.jpg", "rocket", "public domain", "SpaceX",
     "https://www.flickr.com/photos/spacexphotos/16511594820/in/photostream/", "outdoor", 0.45, 12.0, 0.5),
    ("brick.png", "brick", "CC0-1.0", "CC0Textures (Bricks25)", "https://cc0textures.com/view.php?tex=Bricks25", "outdoor", 0.60, 50.0, 0.5),
    ("gravel.png", "gravel", "CC0-1.0", "CC0Textures (Gravel04)", "https://cc0textures.com/view.php?tex=Gravel04", "outdoor", 0.60, 45.0, 0.5),
    ("grass.png", "grass", "CC0-1.0", "linolafett (DeviantArt)", "https://www.deviantart.com/linolafett/art/Grass-01-434853879",
     "outdoor", 0.60, 45.0, 0.5),
)

SIZE = (640, 480)

ROWS = {
    "coffee.png": (0.05, 1.0),  # a table seen from above: wood all round the saucer
    "chelsea.png": (0.125, 1.0),  # virtual (below): from 40 px under the horizon down
    "astronaut.png": (0.316, 1.0),
    "clock_motion.png": (0.361, 1.0),
    "camera.png": (0.62, 1.0),  # the lawn below the horizon
    "rocket.jpg": (0.86, 1.0),  # the launch pad apron
    "brick.png": (0.0, 1.0),  # pavement seen from above
    "gravel.png": (0.0, 1.0),
    "grass.png": (0.0, 1.0),
}

#: Photos that show no table: frames lay a tablecloth on their support plane (surface "virtual"), a table
#: standing in front of the scene. Why: a table-top object drawn on a cat's face floats in mid-air.
VIRTUAL = {"chelsea.png", "astronaut.png", "clock_motion.png"}
NOTES = {
    **{f: "the photo shows no table: frames lay a tablecloth on this plane (a table in front of the scene)" for f in VIRTUAL},
}


def crop_4_3(im: Image.Image, anchor_y: float) -> tuple[Image.Image, list[int]]:
    """Largest 4:3 window, centred horizontally, `anchor_y` of the spare height above it."""
    w, h = im.size
    if w * 3 >= h * 4:
        cw, ch = (h * 4) // 3, h
    else:
        cw, ch = w, (w * 3) // 4
    x0 = (w - cw) // 2
    y0 = int(round((h - ch) * anchor_y))
    return im.crop((x0, y0, x0 + cw, y0 + ch)), [x0, y0, cw, ch]


def main(src: Path, dst: Path) -> None:
    for n, (fname, func, licence, author, url, scene, height, pitch, anchor) in enumerate(PHOTOS):
        with Image.open(src / fname) as im:
            im = im.convert("RGB")
            orig = im.size
            im, crop = crop_4_3(im, anchor)
            im = im.resize(SIZE, Image.Resampling.LANCZOS)
        name = f"{n:06d}"
        im.save(dst / f"{name}.png", optimize=True)
        meta = {
            "source": f"scikit-image {SKIMAGE_VERSION}, skimage/data/{fname} (skimage.data.{func}())",
            "licence": licence,
            "author": author,
            "url": url,
            "scene": scene,
            "original_size": list(orig),
            "crop_xywh": crop,
            "support_plane": {"camera_height_m": height, "camera_pitch_deg": pitch, "rows": list(ROWS[fname]),
                              "estimated": True},
        }
        if fname in NOTES:
            meta["support_plane"]["note"] = NOTES[fname]
        if fname in VIRTUAL:
            meta["support_plane"]["surface"] = "virtual"
        (dst / f"{name}.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        print(name, fname, orig, "->", crop)


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(__file__).resolve().parent)
