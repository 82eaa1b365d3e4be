"""`chocaff render` without --choc: new mixed-reality frames, a valid CHOC root plus the CHOC-AFF splits.

The driver: resolve the inputs once (`chocaff.render.inputs`), write the root's tables
(`chocaff.render.choc_root`), run the frames over processes (`chocaff.runner`) with the job of
`chocaff.render.job` (describe, label pass, RGB backend, compositing, files: one frame's walk), then the
split manifests, the dataset card, report.json and the contact sheet. What a run makes is a
`chocaff.render.config.RenderConfig`; how it goes (workers, progress, executor, output folder) a
`RunOptions`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from chocaff.core.errors import ChocaffError
from chocaff.render.config import RenderConfig, RunOptions
from chocaff.render.inputs import RunInputs, resolve_inputs, write_extra_tables
from chocaff.render.job import NewFrameJob

if TYPE_CHECKING:
    from chocaff.runner.records import RunResult


@dataclass(frozen=True)
class NewRun:
    result: "RunResult"
    summary: dict[str, Any]
    inputs: RunInputs


def run_new(config: RenderConfig, options: RunOptions = RunOptions()) -> "RunResult":
    """Render every planned frame (see run_new_full); returns the runner's RunResult."""
    return run_new_full(config, options).result


def run_new_full(config: RenderConfig, options: RunOptions = RunOptions()) -> NewRun:
    """Render every planned frame, then manifests, dataset card, report.json and contact_sheet.png."""
    from chocaff.core import folder_lock
    from chocaff.core.paths import check_output_dir, make_output_dir

    out = check_output_dir(Path(options.out).resolve())
    inputs = resolve_inputs(config)
    if not inputs.frames:
        raise ChocaffError("no frames to render (the protocol drops every object/background pair)", out)
    make_output_dir(out)  # refuses links planted inside OUT
    with folder_lock.acquire(out):  # before the first write: a refused run leaves OUT as it was
        return _render_locked(config, options, out, inputs)


def _render_locked(config: RenderConfig, options: RunOptions, out: Path, inputs: RunInputs) -> NewRun:
    """run_new_full's writing part, under the output folder's lock."""
    from chocaff.dataset.manifest import write_dataset_card, write_split_manifests
    from chocaff.render import report
    from chocaff.runner.driver import run_frames

    tables = write_extra_tables(out, inputs)
    job = NewFrameJob(config, out, inputs, cycles_threads=options.blender_threads())
    result = run_frames(job, [f.index for f in inputs.frames], out, workers=options.workers, executor=options.executor,
                        ray_address=options.ray_address, resume=options.resume, strict=options.strict,
                        progress=options.progress, description="render (new data)", extra_files=tables)
    splits = tuple(inputs.protocol.splits)
    write_split_manifests(out, result.records, splits=splits)
    summary = report.summarise(result.records, result.failures, splits=splits, run=result)
    report.write_report(out, summary)
    card_config = {**config.to_json(), "backgrounds_used": sorted(inputs.backgrounds),
                   "objects_used": sorted(inputs.objects), "sampler": _sampler_json(config)}
    if inputs.assigned_ids:
        card_config["assigned_object_ids"] = dict(inputs.assigned_ids)
    write_dataset_card(out, protocol=inputs.protocol, records=result.records, config=card_config, seed=config.seed,
                       splits=splits, extra={"source": "new", "notes": list(inputs.notes), **_renderer_card(config),
                                             "background_info": {n: _bg_json(b) for n, b in inputs.backgrounds.items()}})
    if options.contact_sheet and result.records:
        from chocaff.dataset.contact_sheet import write_contact_sheet
        from chocaff.dataset.reader import Dataset

        write_contact_sheet(out, out / "contact_sheet.png", dataset=Dataset.of_records(out, splits, result.records))
    return NewRun(result, summary, inputs)


def _renderer_card(config: RenderConfig) -> dict:
    """What the dataset card says about the RGB backend (nothing for raster runs, as before)."""
    if config.renderer == "raster":
        return {}
    from chocaff.render.cycles import REPRODUCIBILITY

    return {"renderer": {"name": config.renderer, "cycles": config.cycles_options().to_json(),
                         "rgb_bitwise_reproducible": REPRODUCIBILITY}}


def _sampler_json(config: RenderConfig) -> dict:
    from chocaff.scene.sampler import SamplerConfig

    return SamplerConfig(max_clip=config.max_clip).to_json()


def _bg_json(b) -> dict:
    return {"licence": b.licence, "source": b.source, **b.plane_json()}
