"""`chocaff render`: CHOC-AFF labels from a CHOC download (`--choc`), or new mixed-reality data."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from chocaff.render import defaults as D

#: Options that mean something in one mode only; giving one in the other mode is an error, not silently ignored.
CHOC_ONLY = ("indices", "link", "no_images", "qc_threshold", "convention")
NEW_ONLY = ("seed", "frames_per_pair", "table_top_fraction", "backgrounds", "objects", "grasps", "randomise",
            "max_clip", "limit", "renderer", "samples", "denoise", "device", "cycles_threads", "tablecloth",
            "table_patterns", "distractors", "distractor_labels", "second_hand", "light", "shadows", "camera_effects",
            "sleeves", "materials")


def register(app: typer.Typer) -> None:
    @app.command("render")
    def render(
        ctx: typer.Context,
        choc: Optional[Path] = typer.Option(None, "--choc", help="CHOC root (the download holding mixed-reality/): "
                                            "reproduce CHOC-AFF from its annotations and masks."),
        labels: Optional[Path] = typer.Option(None, "--labels", help="Folder of labelled USD files recording their CHOC "
                                              "object id (label-mesh --object-id), or a .json/.toml id -> file mapping."),
        out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output dataset folder (required with --choc; "
                                           "new data default: ./chocaff-data)."),
        protocol: Optional[str] = typer.Option(None, "--protocol", "-p", help="Split protocol TOML, or a bundled name "
                                               "(default: choc_aff with --choc, else default)."),
        indices: Optional[str] = typer.Option(None, "--indices", help="Frames to render, e.g. 1-5000,7001 "
                                              "(default: every annotation under ROOT)."),
        workers: Optional[int] = typer.Option(D.WORKERS, "--workers", "-j", help="Worker processes (default: all cores)."),
        gl: str = typer.Option(D.GL_PLATFORM, "--gl", help="OpenGL platform: egl, osmesa or auto (EGL, then OSMesa)."),
        strict: bool = typer.Option(False, "--strict", help="Stop at the first failed frame."),
        link: bool = typer.Option(True, "--link/--copy", help="Hard-link (default) or copy rgb/ and mask/ into the splits."),
        no_images: bool = typer.Option(False, "--no-images", help="Write only affordance/ and label/, not rgb/ and mask/."),
        qc_threshold: float = typer.Option(D.QC_THRESHOLD, "--qc-threshold", help="Frames whose rendered-vs-CHOC object IoU is "
                                           "below this are listed in the report."),
        camera: Optional[Path] = typer.Option(None, "--camera", help="Camera JSON (fx, fy, cx, cy, width, height); "
                                              "default: the CHOC camera at the input images' size."),
        convention: str = typer.Option(D.ALIGNMENT, "--convention", help="Grasp alignment angle: choc (applied, as CHOC's "
                                       "renderer did) or none (annotations made without it)."),
        executor: str = typer.Option(D.EXECUTOR, "--executor", help="local worker processes, or ray."),
        ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster address (with --executor ray)."),
        resume: bool = typer.Option(True, "--resume/--no-resume", help="Skip frames a previous run completed."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show the progress bar."),
        # ---- new mixed-reality data (no --choc): chocaff.render.new
        seed: int = typer.Option(D.SEED, "--seed", help="New data: run seed (per-frame seeds come from it and the index)."),
        frames_per_pair: int = typer.Option(D.FRAMES_PER_PAIR, "--frames-per-pair", help="New data: frames per (object, background) pair."),
        table_top_fraction: float = typer.Option(D.TABLE_TOP_FRACTION, "--table-top-fraction", help="New data: share of frames with the "
                                                 "object standing on the support plane instead of held."),
        backgrounds: Optional[Path] = typer.Option(None, "--backgrounds", help="New data: folder of background photos "
                                                   "(+ optional per-photo JSON); default: the bundled ones."),
        objects: Optional[Path] = typer.Option(None, "--objects", help="New data: folder of labelled USD containers "
                                               "(default: the bundled library); files without an object id get "
                                               "the next free ids >= 1000 in sorted name order (recorded in "
                                               "dataset.json)."),
        grasps: Optional[Path] = typer.Option(None, "--grasps", help="New data: grasp folder or CHOC root with "
                                              "grasps/ (default: the bundled grasps)."),
        randomise: bool = typer.Option(D.RANDOMISE, "--randomise/--no-randomise", help="New data: colour jitter, blur and "
                                       "noise on the composited RGB (recorded per frame)."),
        max_clip: float = typer.Option(D.MAX_CLIP, "--max-clip", help="New data: largest share of the object's projected box "
                                       "allowed outside the image (0: fully inside)."),
        limit: Optional[int] = typer.Option(None, "--limit", help="New data: render only the first N planned frames."),
        # ---- the RGB backend (new data): chocaff.render.cycles
        renderer: str = typer.Option(D.RENDERER, "--renderer", help="New data: RGB by raster (pyrender), cycles "
                                     "(Blender Cycles: refracting glass, soft shadows, subsurface skin; needs "
                                     "`chocaff setup-cycles`) or hybrid (Cycles only for frames with a glass object). "
                                     "Labels, masks, depth and amodal are the same bytes with every backend."),
        samples: int = typer.Option(D.CYCLES_SAMPLES, "--samples", help="Cycles: samples per pixel."),
        denoise: bool = typer.Option(D.CYCLES_DENOISE, "--denoise/--no-denoise", help="Cycles: OpenImageDenoise."),
        device: str = typer.Option(D.CYCLES_DEVICE, "--device", help="Cycles: CPU, or CUDA/OPTIX/HIP/ONEAPI/METAL "
                                   "where such a GPU exists."),
        cycles_threads: int = typer.Option(D.CYCLES_THREADS, "--cycles-threads", help="Cycles: threads per Blender "
                                           "process (0: cores / workers; 1 per Ray actor)."),
        tablecloth: bool = typer.Option(D.TABLECLOTH, "--tablecloth/--no-tablecloth", help="New data: lay a random "
                                        "table (wood, laminate, stone, glass, cloth, place mats; lit by the frame's "
                                        "light) on the support plane of backgrounds that show none "
                                        "(support_plane.surface \"virtual\", e.g. the bundled room views); recorded per frame."),
        table_patterns: float = typer.Option(D.TABLE_PATTERNS, "--table-patterns", help="New data: share (0..1) of "
                                             "those tables that are strong-pattern cloths (checks, stripes, dots)."),
        distractors: bool = typer.Option(D.DISTRACTORS, "--distractors/--no-distractors", help="New data: on those "
                                         "backgrounds, 0-3 everyday objects (can, book, ball, bottle, carton) stand on "
                                         "the plane, with 0-2 other containers of the run's library, 2 cm or more "
                                         "from the object, the arm and each other, labelled background."),
        distractor_labels: str = typer.Option(D.DISTRACTOR_LABELS, "--distractor-labels", help="New data: background "
                                              "(default) or affordance: other containers among the distractors carry "
                                              "their own graspable/contain labels in the split label images (the "
                                              "CHOC root still describes the held object only); recorded per frame."),
        second_hand: bool = typer.Option(D.SECOND_HAND, "--second-hand/--no-second-hand", help="New data: on those "
                                         "backgrounds, about a third of the frames get a second human arm (another "
                                         "grasp's mesh, no object) resting on the plane, class arm (3), CHOC mask "
                                         "200; recorded per frame."),
        sleeves: bool = typer.Option(D.SLEEVES, "--sleeves/--no-sleeves", help="New data: half the hand-held frames' "
                                     "arms wear a sleeve of random cloth (from a drawn distance past the wrist, "
                                     "sometimes with a cuff), part of the arm class; labels are the same either way."),
        light: str = typer.Option(D.LIGHT, "--light", help="New data: environment (image-based light from a bundled "
                                  "HDRI or the photo itself, matched to the photo) or flat (key + fill + ambient)."),
        shadows: bool = typer.Option(D.SHADOWS, "--shadows/--no-shadows", help="New data: object and arm shadows on the "
                                     "photo's support plane (where its JSON gives one) and on each other."),
        materials: str = typer.Option(D.MATERIALS, "--materials", help="New data: what containers are drawn with: "
                                      "auto (a scan's own texture where its USD carries one, else its USD material), "
                                      "scan (the same; a missing texture is an error), random (a per-frame material, "
                                      "textures ignored)."),
        camera_effects: str = typer.Option(D.CAMERA_EFFECTS, "--camera-effects", help="New data: all, none, or a comma "
                                           "list of defocus,motion,noise,vignetting,jpeg (RGB only, recorded per frame)."),
    ) -> None:
        """Render affordance labels (0 background, 1 graspable, 2 contain, 3 arm) into OUT/<split>/."""
        from chocaff.core.errors import ChocaffError

        # typer vendors its own click, so compare the source by name, not by click's enum
        given = {name for name in (*CHOC_ONLY, *NEW_ONLY)
                 if getattr(ctx.get_parameter_source(name), "name", "") in ("COMMANDLINE", "ENVIRONMENT")}
        wrong = sorted(given & set(NEW_ONLY if choc is not None else CHOC_ONLY))
        if wrong:
            flags = ", ".join("--" + n.replace("_", "-") for n in wrong)
            mode = "new data (without --choc)" if choc is not None else "render --choc"
            raise ChocaffError(f"{flags} only appl{'y' if len(wrong) > 1 else 'ies'} to {mode}; remove {'them' if len(wrong) > 1 else 'it'}")
        _check_options(out=out or Path(D.NEW_OUT), workers=workers)
        from chocaff.scene.distractors import clutter_option_problem

        problem = clutter_option_problem(tablecloth, "distractors" in given and distractors,
                                         "second_hand" in given and second_hand)
        if problem:
            raise ChocaffError(problem)
        if choc is None:
            code = _render_new(out=out or Path(D.NEW_OUT), protocol=protocol or D.NEW_PROTOCOL, seed=seed,
                               frames_per_pair=frames_per_pair, table_top_fraction=table_top_fraction,
                               backgrounds=backgrounds, objects=objects or labels, grasps=grasps, workers=workers,
                               gl=gl, randomise=randomise, max_clip=max_clip, limit=limit, camera=camera,
                               light=light, shadows=shadows, camera_effects=camera_effects,
                               executor=executor, ray_address=ray_address, strict=strict, resume=resume,
                               progress=progress, renderer=renderer,
                               cycles=dict(samples=samples, denoise=denoise, device=device, threads=cycles_threads),
                               tablecloth=tablecloth, table_patterns=table_patterns, distractors=distractors,
                               sleeves=sleeves, distractor_labels=distractor_labels, second_hand=second_hand,
                               materials=materials)
            raise typer.Exit(code)
        if labels is None:
            raise ChocaffError("--labels DIR is required with --choc")
        if out is None:
            raise ChocaffError("--out DIR is required with --choc")
        protocol = protocol or D.CHOC_PROTOCOL
        code = _render_choc(choc=choc, labels=labels, out=out, protocol=protocol, indices=indices, workers=workers,
                            gl=gl, strict=strict, files="none" if no_images else ("link" if link else "copy"),
                            qc_threshold=qc_threshold, camera=camera, convention=convention, executor=executor,
                            ray_address=ray_address, resume=resume, progress=progress)
        raise typer.Exit(code)


def _check_options(*, out: Path, workers: Optional[int]) -> None:
    """What both modes share, checked before any input is read and blamed by name (new data's own values are
    checked when its RenderConfig is built)."""
    from chocaff.core.paths import check_output_dir
    from chocaff.render.config import RunOptions

    RunOptions(out=out, workers=workers)
    check_output_dir(out, "--out")


def _render_choc(*, choc: Path, labels: Path, out: Path, protocol: str, indices: Optional[str], workers: Optional[int],
                 gl: str, strict: bool, files: str, qc_threshold: float, camera: Optional[Path], convention: str,
                 executor: str, ray_address: Optional[str], resume: bool, progress: bool) -> int:
    from rich.console import Console

    from chocaff.render import report
    from chocaff.core.camera import read_intrinsics
    from chocaff.choc.layout import list_indices
    from chocaff.render.choc import build_config, probe_intrinsics, run_choc
    from chocaff.runner.shards import parse_indices
    from renderers.platform import select

    select(gl)  # fail early (missing library) and before anything imports OpenGL
    frames = parse_indices(indices) if indices else list_indices(choc)
    # the CHOC camera at the input images' resolution, unless a camera file says otherwise
    intrinsics = read_intrinsics(camera) if camera is not None else probe_intrinsics(choc, frames)
    config = build_config(choc, labels, out, protocol=protocol, intrinsics=intrinsics, platform=gl,
                          alignment=convention, files=files, qc_threshold=qc_threshold)
    console = Console()
    if not frames:
        console.print(f"[yellow]no annotations found under {choc}[/yellow]")
    run = run_choc(config, frames, workers=workers, executor=executor, ray_address=ray_address, strict=strict,
                   resume=resume, progress=progress)
    done_now = len(run.result.records) - run.result.skipped + len(run.result.failures)
    report.print_summary(run.summary, seconds=run.result.seconds, frames_done=done_now, console=console)
    if run.result.skipped:
        console.print(f"{run.result.skipped} frame(s) skipped: done by a previous run")
    console.print(f"report: {out / report.REPORT_NAME}")
    return run.result.exit_code


def _render_new(*, out: Path, protocol: str, seed: int, frames_per_pair: int, table_top_fraction: float,
                backgrounds: Optional[Path], objects: Optional[Path], grasps: Optional[Path], workers: Optional[int],
                gl: str, randomise: bool, max_clip: float, limit: Optional[int], camera: Optional[Path], executor: str,
                ray_address: Optional[str], strict: bool, resume: bool, progress: bool, renderer: str = D.RENDERER,
                cycles: Optional[dict] = None, tablecloth: bool = D.TABLECLOTH,
                table_patterns: float = D.TABLE_PATTERNS,
                distractors: bool = D.DISTRACTORS, light: str = D.LIGHT, shadows: bool = D.SHADOWS,
                camera_effects: str = D.CAMERA_EFFECTS, sleeves: bool = D.SLEEVES,
                distractor_labels: str = D.DISTRACTOR_LABELS, second_hand: bool = D.SECOND_HAND,
                materials: str = D.MATERIALS) -> int:
    """New mixed-reality data from containers, grasps and background photos (chocaff.render.new)."""
    from rich.console import Console

    from chocaff.core.camera import CHOC_INTRINSICS, read_intrinsics
    from chocaff.render import report
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.new import run_new_full
    from chocaff.scene.look import Look
    from renderers.platform import select

    opts = dict(cycles or {})
    threads = int(opts.pop("threads", 0) or 0)
    options = RunOptions(out=out, workers=workers, resume=resume, progress=progress, executor=executor,
                         ray_address=ray_address, strict=strict, cycles_threads=threads)
    cycles_options = None
    if renderer != "raster":
        from chocaff.render.cycles import CyclesOptions

        cycles_options = CyclesOptions(**opts)
    # every value is checked here, once, before anything is read (RenderConfig.__post_init__)
    config = RenderConfig(seed=seed, frames_per_pair=frames_per_pair, table_top_fraction=table_top_fraction,
                          backgrounds=backgrounds, objects=objects, grasps=grasps, protocol=protocol, gl=gl,
                          randomise=randomise, max_clip=max_clip, limit=limit,
                          intrinsics=CHOC_INTRINSICS if camera is None else read_intrinsics(camera),
                          renderer=renderer, cycles=cycles_options, tablecloth=tablecloth,
                          table_patterns=table_patterns, distractors=distractors, sleeves=sleeves,
                          distractor_labels=distractor_labels, second_hand=second_hand, materials=materials,
                          look=Look.from_options(light, shadows, camera_effects))
    select(gl)
    if renderer != "raster":
        from renderers.cycles.client import check_blender_python, require_blender_python

        check_blender_python(require_blender_python())  # fail before any frame: `chocaff setup-cycles` builds it
    console = Console()
    run = run_new_full(config, options)
    done_now = len(run.result.records) - run.result.skipped + len(run.result.failures)
    report.print_summary(run.summary, seconds=run.result.seconds, frames_done=done_now, console=console)
    if run.result.skipped:
        console.print(f"{run.result.skipped} frame(s) skipped: done by a previous run")
    for note in run.inputs.notes:
        console.print(f"[yellow]note:[/yellow] {note}")
    console.print(f"dataset: {out}  (CHOC root: {out / 'mixed-reality'}; report: {out / report.REPORT_NAME}; "
                  f"contact sheet: {out / 'contact_sheet.png'})")
    return run.result.exit_code
