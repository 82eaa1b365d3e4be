"""The runner's job for new data: one frame = describe, label pass, an RGB backend, compositing, files.

The walk of a frame, each stage once and downwards: `chocaff.render.describe` draws the frame (poses,
clutter, skin, light, camera; the exact label pass checks the pose) -> an RGB backend draws its layers
(`chocaff.render.raster` or `chocaff.render.cycles`, picked per frame for hybrid runs) ->
`chocaff.scene.look.compose` composites them -> `chocaff.render.frame_files` writes the frame.
The job is picklable (configuration and inputs only); renderers are made in `setup()`, in the worker.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from chocaff.render.config import RenderConfig
    from chocaff.render.cycles import CyclesBackend
    from chocaff.render.describe import FrameDescriber
    from chocaff.render.inputs import RunInputs
    from chocaff.render.raster import RasterBackend
    from chocaff.runner.records import FrameOutcome
    from chocaff.scene.environment import EnvironmentCache
    from chocaff.scene.frame import FrameDescription
    from renderers.label_renderer import LabelRenderer


class NewFrameJob:
    """The runner's FrameJob for new data (`chocaff.runner.records.FrameJob`)."""

    def __init__(self, config: "RenderConfig", out: Path, inputs: "RunInputs", *, cycles_threads: int = 0) -> None:
        self.config = config
        self.out = Path(out)
        self.inputs = inputs
        self.cycles_threads = int(cycles_threads)
        self._init_caches()

    def _init_caches(self) -> None:
        self._labels: LabelRenderer | None = None
        self._describer: FrameDescriber | None = None
        self._raster: RasterBackend | None = None
        self._cycles: CyclesBackend | None = None
        self._environments: EnvironmentCache | None = None

    def __getstate__(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("config", "out", "inputs", "cycles_threads")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._init_caches()

    def fingerprint(self) -> str:
        plan = [asdict(f) for f in sorted(self.inputs.frames, key=lambda f: f.index)]
        payload = {"config": self.config.to_json(), "plan": plan,
                   "objects": {str(k): str(v.path) for k, v in sorted(self.inputs.objects.items())}}
        return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()

    def setup(self) -> None:
        from chocaff.render.describe import FrameDescriber
        from chocaff.render.raster import RasterBackend
        from chocaff.scene.environment import EnvironmentCache
        from renderers.label_renderer import process_renderer

        cfg, inputs = self.config, self.inputs
        self._labels = process_renderer(cfg.intrinsics, platform=cfg.gl)
        self._environments = environments = EnvironmentCache()
        self._describer = FrameDescriber(cfg, {f.index: f for f in inputs.frames}, inputs.backgrounds,
                                         inputs.grasps, inputs.assets(), self._labels, environments)
        if cfg.renderer != "cycles":
            self._raster = RasterBackend(cfg.intrinsics, environments, platform=cfg.gl)

    def teardown(self) -> None:
        # Label renderer first: pyrender's renderer terminates the EGL display both contexts share.
        if self._labels is not None:
            self._labels.close()
        if self._raster is not None:
            self._raster.close()
        if self._cycles is not None:
            self._cycles.close()
        self._init_caches()

    @property
    def describer(self) -> "FrameDescriber":
        if self._describer is None:
            self.setup()
        assert self._describer is not None
        return self._describer

    def backend_name(self, frame: "FrameDescription") -> str:
        """raster or cycles for this frame: hybrid runs send only frames with a glass object to Cycles."""
        r = self.config.renderer
        return "cycles" if r == "cycles" or (r == "hybrid" and frame.has_glass) else "raster"

    def backend(self, frame: "FrameDescription") -> "RasterBackend | CyclesBackend":
        if self.backend_name(frame) == "raster":
            assert self._raster is not None
            return self._raster
        return self.cycles_backend()

    def cycles_backend(self) -> "CyclesBackend":
        """This process's Blender worker, started at its first Cycles frame: one per runner worker or Ray actor,
        closed in teardown; hybrid runs without glass frames start none."""
        if self._cycles is None:
            from chocaff.render.cycles import CyclesBackend

            self._cycles = CyclesBackend(self.config.cycles_options(), self.cycles_threads,
                                         environments=self._environments)
        return self._cycles

    def process(self, index: str) -> "FrameOutcome":
        from chocaff.render.frame_files import write_frame
        from chocaff.runner.records import FrameOutcome
        from chocaff.scene.look import compose

        frame, views = self.describer.describe(index)
        layers = self.backend(frame).layers(frame, views)
        rgb, camera = compose(frame, layers, views.depth, views.instance)
        record, files = write_frame(self.out, frame, views, rgb, {**frame.record(), **camera, **layers.record})
        return FrameOutcome(index, record, None, files)
