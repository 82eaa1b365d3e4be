"""`chocaff describe-background`: write the placement geometry of a user's photo into its JSON, with a preview."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    @app.command("describe-background")
    def describe_background(
        photo: Path = typer.Argument(..., help="The background photo (.png/.jpg)."),
        camera_height: float = typer.Option(..., "--camera-height", help="Metres from the camera down to the table "
                                            "(or floor) the photo shows."),
        pitch: Optional[float] = typer.Option(None, "--pitch", help="Degrees the camera looks down (0: level)."),
        horizon: Optional[float] = typer.Option(None, "--horizon", help="Or: the image row (pixels, at the dataset "
                                                "size) where the table plane's horizon lies; gives the pitch."),
        rows: str = typer.Option("0.5,1.0", "--rows", help="TOP,BOTTOM: fractions of the image height where the "
                                 "surface shows (table-top objects stand there)."),
        surface: str = typer.Option("photo", "--surface", help="photo (the photo shows the surface) or virtual "
                                    "(it shows none; renders lay a table on the plane)."),
        cube: float = typer.Option(0.1, "--cube", help="Edge (metres) of the cube drawn on the plane in the preview."),
        preview: Optional[Path] = typer.Option(None, "--preview", "-p", help="Write the photo with the plane's "
                                               "grid (10 cm squares), horizon and a cube standing on it."),
        camera: Optional[Path] = typer.Option(None, "--camera", help="Camera JSON (default: CHOC's camera)."),
    ) -> None:
        """Record a photo's support plane (camera height and pitch, surface rows, metric scale) in PHOTO.json,
        the file `chocaff render --backgrounds` reads; keys already there (licence, source) are kept."""
        from rich.console import Console

        from chocaff.core.camera import CHOC_INTRINSICS, read_intrinsics
        from chocaff.core.errors import ChocaffError
        from chocaff.scene.describe import describe_photo

        from chocaff.core.paths import check_output_file

        # both outputs checked before any work: a preview under a file, a read-only photo folder (one line)
        check_output_file(photo.with_suffix(".json"), "PHOTO.json")
        if preview is not None:
            check_output_file(preview, "--preview")
        k = CHOC_INTRINSICS if camera is None else read_intrinsics(camera)
        try:
            r0, r1 = (float(v) for v in rows.split(","))
        except ValueError:
            raise ChocaffError(f"--rows {rows!r}: expected TOP,BOTTOM fractions like 0.5,1.0") from None
        if (pitch is None) == (horizon is None):
            raise ChocaffError("give exactly one of --pitch and --horizon")
        data = describe_photo(photo, k, camera_height_m=camera_height, pitch_deg=pitch, horizon_px=horizon,
                              rows=(r0, r1), surface=surface, preview=preview, cube_m=cube)
        plane = data["support_plane"]
        Console().print(f"{photo.with_suffix('.json')}: camera {plane['camera_height_m']} m above the plane, pitched "
                        f"{plane['camera_pitch_deg']:.2f} deg down, horizon at row {data['horizon_row']:.1f}"
                        + (f"; preview {preview}" if preview else ""))
