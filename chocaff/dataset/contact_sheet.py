"""Contact sheets: a grid of frames with their labels overlaid, captions and a class legend.

The building blocks are public so other tools reuse them: `overlay_labels`
(semi-transparent class colours on an image), `compose_sheet` (tiles + captions
+ legend into one image) and `render_contact_sheet` (frames of a dataset, with
an optional `predict` callable that adds a prediction tile beside the ground
truth, as `chocaff evaluate` does).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from chocaff.core.classes import CLASSES, colour_lut

TILE_WIDTH = 256
_PAD = 6
_CAPTION_H = 18
_LINE_H = 15
_BG = (40, 40, 40)
_FG = (235, 235, 235)


def _font(size: int = 13):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: fixed bitmap font only
        return ImageFont.load_default()


def class_boundaries(label: np.ndarray) -> np.ndarray:
    """(H,W) bool: foreground pixels with a 4-neighbour of another class (or the image edge excluded)."""
    edge = np.zeros(label.shape, bool)
    edge[:, 1:] |= label[:, 1:] != label[:, :-1]
    edge[:, :-1] |= label[:, :-1] != label[:, 1:]
    edge[1:, :] |= label[1:, :] != label[:-1, :]
    edge[:-1, :] |= label[:-1, :] != label[1:, :]
    return edge & (label > 0)


def overlay_labels(rgb: np.ndarray, label: np.ndarray, *, alpha: float = 0.5, outline: bool = True) -> np.ndarray:
    """Blend class colours over `rgb` where `label` > 0 (background pixels stay as they are).

    outline=True also draws each region's border in the full class colour, so
    thin parts and the white arm stay visible on bright photos.
    """
    if rgb.shape[:2] != label.shape[:2]:
        raise ValueError(f"image {rgb.shape[:2]} and label {label.shape[:2]} differ in size")
    lut = colour_lut()
    colours = lut[label].astype(np.float32)
    out = rgb.astype(np.float32)
    fg = label > 0
    out[fg] = (1.0 - alpha) * out[fg] + alpha * colours[fg]
    out = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    if outline:
        edge = class_boundaries(label)
        out[edge] = lut[label[edge]]
    return out


def _thumbnail(img: np.ndarray, width: int) -> Image.Image:
    im = Image.fromarray(img)
    if im.width != width:
        h = max(1, round(im.height * width / im.width))
        im = im.resize((width, h), Image.Resampling.BILINEAR)
    return im


def _fit(draw: ImageDraw.ImageDraw, text: str, width: int, font) -> str:
    """`text`, shortened with an ellipsis until it fits `width` pixels."""
    if draw.textlength(text, font=font) <= width:
        return text
    while text and draw.textlength(text + "...", font=font) > width:
        text = text[:-1]
    return text + "..."


def _legend_items(d: ImageDraw.ImageDraw, font):
    x = _PAD
    for c in CLASSES:
        text = f"{c.id} {c.name}"
        yield x, c, text
        x += 30 + int(d.textlength(text, font=font))


def legend_width(font=None) -> int:
    """Pixels the legend row needs."""
    font = font or _font()
    d = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    x, c, text = list(_legend_items(d, font))[-1]
    return x + 20 + int(d.textlength(text, font=font)) + _PAD


def legend_image(width: int, *, font=None) -> Image.Image:
    """One row: a colour swatch and the name of every class."""
    font = font or _font()
    im = Image.new("RGB", (width, _CAPTION_H + 2 * _PAD), _BG)
    d = ImageDraw.Draw(im)
    for x, c, text in _legend_items(d, font):
        d.rectangle([x, _PAD + 2, x + 14, _PAD + 16], fill=c.colour, outline=_FG)
        d.text((x + 20, _PAD + 2), text, fill=_FG, font=font)
    return im


def compose_sheet(
    tiles: Sequence[tuple[np.ndarray, str]],
    *,
    columns: int = 4,
    tile_width: int = TILE_WIDTH,
    title: str | None = None,
    legend: bool = True,
) -> np.ndarray:
    """Lay out (image, caption) tiles in a grid with an optional title and class legend; (H,W,3) uint8."""
    font = _font()
    columns = max(1, min(columns, len(tiles) or 1))
    thumbs = [(_thumbnail(img, tile_width), cap) for img, cap in tiles]
    tile_h = max((t.height for t, _ in thumbs), default=tile_width * 3 // 4)
    n_lines = max((len(cap.split("\n")) for _, cap in thumbs), default=1)
    cap_h = _LINE_H * n_lines + 4
    rows = (len(thumbs) + columns - 1) // columns
    width = max(columns * (tile_width + _PAD) + _PAD, legend_width(font) if legend else 0)
    top = (_CAPTION_H + _PAD) if title else 0
    grid_h = rows * (tile_h + cap_h + _PAD) + _PAD
    leg = legend_image(width, font=font) if legend else None
    sheet = Image.new("RGB", (width, top + grid_h + (leg.height if leg else 0)), _BG)
    d = ImageDraw.Draw(sheet)
    if title:
        d.text((_PAD, _PAD), title, fill=_FG, font=font)
    for i, (thumb, cap) in enumerate(thumbs):
        r, c = divmod(i, columns)
        x = _PAD + c * (tile_width + _PAD)
        y = top + _PAD + r * (tile_h + cap_h + _PAD)
        sheet.paste(thumb, (x, y))
        for k, line in enumerate(cap.split("\n")):
            d.text((x, y + thumb.height + 2 + k * _LINE_H), _fit(d, line, tile_width, font), fill=_FG, font=font)
    if leg:
        sheet.paste(leg, (0, top + grid_h))
    return np.asarray(sheet, dtype=np.uint8).copy()


def pick_frames(ds, *, split: str | None = None, n: int = 16, seed: int = 0):
    """n frames, seeded; spread evenly over the splits when none is named; in (split, index) order."""
    splits = [split] if split else [s for s in ds.splits if ds.records(s)]
    if split is not None:
        ds.records(split)  # raises on an unknown split
    rng = np.random.default_rng(seed)
    pools = {s: list(ds.records(s)) for s in splits}
    order = {s: rng.permutation(len(pools[s])).tolist() for s in splits}
    chosen: dict[str, list] = {s: [] for s in splits}
    total = 0
    while total < n and any(order.values()):
        for s in splits:
            if order[s] and total < n:
                chosen[s].append(pools[s][order[s].pop(0)])
                total += 1
    return [r for s in splits for r in sorted(chosen[s], key=lambda r: r.index)]


def render_contact_sheet(
    root: "str | Path",
    *,
    split: str | None = None,
    n: int = 16,
    seed: int = 0,
    columns: int | None = None,
    tile_width: int = TILE_WIDTH,
    alpha: float = 0.5,
    predict: "Callable[[object, np.ndarray], np.ndarray] | None" = None,
    records: Sequence | None = None,
    title: str | None = None,
    dataset=None,
) -> np.ndarray:
    """A contact sheet of dataset `root`: rgb with the label overlaid, captioned with split, index and object id.

    predict(record, rgb) -> (H,W) uint8 labels adds a second tile per frame (the
    prediction overlay, captioned "prediction"); `records` picks the frames explicitly; `dataset` (a
    chocaff.dataset.reader.Dataset) is the dataset already open (a render's rows in memory).
    """
    from chocaff.dataset.reader import open_dataset

    ds = dataset if dataset is not None else open_dataset(root, allow_incomplete=True)  # a partial run's too
    chosen = list(records) if records is not None else pick_frames(ds, split=split, n=n, seed=seed)
    tiles = []
    for r in chosen:
        rgb = ds.read(r, "rgb")
        label = ds.read(r, "label") if "label" in r.files else np.zeros(rgb.shape[:2], np.uint8)
        cap = f"{r.split}\n{r.index}  obj {r.object_id}"
        tiles.append((overlay_labels(rgb, label, alpha=alpha), cap))
        if predict is not None:
            tiles.append((overlay_labels(rgb, np.asarray(predict(r, rgb), dtype=np.uint8), alpha=alpha),
                          f"prediction\n{r.index}  obj {r.object_id}"))
    if columns is None:
        columns = 4
    if title is None:
        name = (ds.card.get("protocol") or {}).get("name") if isinstance(ds.card.get("protocol"), dict) else None
        title = f"{Path(root).name}: {len(chosen)} frames" + (f", protocol {name}" if name else "") + (f", split {split}" if split else "")
    return compose_sheet(tiles, columns=columns, tile_width=tile_width, title=title)


def write_contact_sheet(root: "str | Path", out_png: "str | Path", **kw) -> Path:
    """render_contact_sheet(root, **kw) written atomically as a PNG; returns the path."""
    from chocaff.core.images import write_png

    out_png = Path(out_png)
    write_png(out_png, render_contact_sheet(root, **kw))
    return out_png
