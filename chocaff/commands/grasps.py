"""`chocaff build-grasps`: fit hands to the bundled containers and write the grasp folder."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("build-grasps")
    def build_grasps(
        out: Path | None = typer.Option(
            None, "--out", "-o", help="Output folder (default: the bundled cad_labels/grasps/)."
        ),
        objects: str | None = typer.Option(
            None, "--objects", help="Only these object ids, e.g. '0-5,29' or the real models' '1000-1014' (the "
            "tables then list only them, unless --add)."
        ),
        add: bool = typer.Option(
            False, "--add", help="Keep the other objects' grasps in the tables (fit new objects, refit nothing else)."
        ),
        hand: str = typer.Option(
            "anatomical", "--hand", help="anatomical (the bundled grasps: MakeHuman's CC0 skinned forearm and hand, "
            "contact rule: no vertex 2 mm inside, >= 4 fingertips within 5 mm, no self-intersection) or procedural "
            "(chocaff 0.2's box-and-capsule arm, >= 3 fingertips)."
        ),
    ) -> None:
        """Fit right and left hand+arm meshes (bottom, natural, top grasps) to the bundled containers.

        Writes meshes/NNNN.glb, grasp_datastructure.json, graspId_2_objectId.json and
        mapping_graspID_2_changeAngle.json in CHOC's layout; grasp id = 6*object + 3*hand + type.
        """
        from rich.console import Console

        from chocaff.core.errors import ChocaffError
        from chocaff.hands.build import build_grasp_folder
        from chocaff.hands.grasps import bundled_grasps_dir

        ids: list[int] | None = None
        if objects:
            ids = []
            try:
                for part in objects.split(","):
                    part = part.strip()
                    if "-" in part:
                        a, b = part.split("-", 1)
                        ids.extend(range(int(a), int(b) + 1))
                    elif part:
                        ids.append(int(part))
            except ValueError:
                raise ChocaffError(f"--objects {objects!r}: expected ids like '0-5,29'") from None
            if any(not (0 <= i < 48 or i >= 1000) for i in ids):
                raise ChocaffError(f"--objects {objects!r}: object ids are 0..47 (procedural) or 1000 and up (real "
                                   "models in the library folder)")
        from chocaff.hands.arms import HANDS, hand_model

        if hand not in HANDS:
            raise ChocaffError(f"--hand {hand!r}: expected {' or '.join(HANDS)}")
        model = hand_model(hand)
        target = out if out is not None else bundled_grasps_dir()
        console = Console()

        def progress(oid: int, name: str) -> None:
            console.print(f"  object {oid:2d} {name:<20} fitted")

        try:
            rows = build_grasp_folder(target, ids, progress=progress, model=model, keep_others=add)
        except ValueError as exc:
            raise ChocaffError(str(exc), target) from None
        worst = max(r["contact"]["max_penetration_mm"] for r in rows)
        share = min(r["contact"]["share_within_2mm"] for r in rows)
        console.print(
            f"[bold]{len(rows)}[/bold] grasps written to {target} "
            f"(worst vertex penetration {worst:.2f} mm, lowest share within 2 mm {share:.4f})"
        )
