"""What a new-data run makes (`RenderConfig`) and how it goes (`RunOptions`): two records, each validated once.

Why two: the dataset card, the resume fingerprint and the frames' bytes depend on the first only;
workers, progress bars, the executor, the output folder and Blender's thread count never change a
byte (the tests check it), so they live apart and are never recorded as part of what was made.
Both records check their own values when built (`__post_init__`), naming the CLI flag, so
`chocaff render` and the Python API refuse the same inputs with the same line.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from chocaff.core.camera import CHOC_INTRINSICS, Intrinsics
from chocaff.core.errors import ChocaffError
from chocaff.render import defaults
from chocaff.scene.look import Look

if TYPE_CHECKING:
    from chocaff.render.cycles import CyclesOptions

#: How distractor containers are labelled in the split `label` images (everyday objects are background either way).
DISTRACTOR_LABEL_MODES = ("background", "affordance")


@dataclass(frozen=True)
class RenderConfig:
    """A `chocaff render` run without --choc: every field changes the output. Paths None mean the bundled assets."""

    seed: int = defaults.SEED
    frames_per_pair: int = defaults.FRAMES_PER_PAIR
    table_top_fraction: float = defaults.TABLE_TOP_FRACTION
    backgrounds: Path | None = None
    objects: Path | None = None  # folder of labelled USD (or a mapping file); None: cad_labels/
    grasps: Path | None = None  # grasp folder or CHOC root; None: bundled grasps
    protocol: str = defaults.NEW_PROTOCOL
    gl: str = defaults.GL_PLATFORM
    randomise: bool = defaults.RANDOMISE
    tablecloth: bool = defaults.TABLECLOTH  # a table (wood, stone, cloth...) on virtual support planes
    table_patterns: float = defaults.TABLE_PATTERNS  # share of those tables that are strong-pattern cloths
    distractors: bool = defaults.DISTRACTORS
    sleeves: bool = defaults.SLEEVES  # some frames' arms wear a sleeve (chocaff.scene.skin)
    arm_look: bool = True  # per-frame skin tone and texture (chocaff.scene.skin); False: the grasp's flat tone
    #: other containers among the distractors: "background" (class 0) or "affordance" (their own graspable/contain
    #: labels in the split `label` images; the CHOC root still describes the held object only)
    distractor_labels: str = defaults.DISTRACTOR_LABELS
    second_hand: bool = defaults.SECOND_HAND
    max_clip: float = defaults.MAX_CLIP
    intrinsics: Intrinsics = CHOC_INTRINSICS
    object_ids: tuple[int, ...] | None = None  # restrict to these objects
    background_names: tuple[str, ...] | None = None  # restrict to these photos
    limit: int | None = None  # only the first N planned frames (quick looks, tests)
    look: Look = field(default_factory=Look)  # light, shadows, camera effects of the RGB (chocaff.scene.look)
    #: RGB backend: raster (pyrender), cycles (Blender Cycles, chocaff.render.cycles) or hybrid (Cycles only for
    #: frames with a glass object); labels, masks, depth and amodal come from the exact renderer either way.
    renderer: str = defaults.RENDERER
    cycles: "CyclesOptions | None" = None  # Cycles' settings (None: its defaults) when renderer is not raster
    #: what containers are drawn with: auto | scan | random (chocaff.render.defaults.MATERIAL_MODES)
    materials: str = defaults.MATERIALS

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ChocaffError(f"--seed must be a non-negative integer, got {self.seed!r}")
        from chocaff.core.limits import check_frames

        check_frames(self.frames_per_pair, "--frames-per-pair")
        if not 0.0 <= self.table_top_fraction <= 1.0:
            raise ChocaffError(f"--table-top-fraction must be within 0..1, got {self.table_top_fraction}")
        if not 0.0 <= self.table_patterns <= 1.0:
            raise ChocaffError(f"--table-patterns must be within 0..1, got {self.table_patterns}")
        if not 0.0 <= self.max_clip < 1.0:
            raise ChocaffError(f"--max-clip must be within 0..1, got {self.max_clip}")
        if self.limit is not None:
            check_frames(self.limit, "--limit")
        if self.renderer not in defaults.RENDERERS:
            raise ChocaffError(f"--renderer must be one of {', '.join(defaults.RENDERERS)}, got {self.renderer!r}")
        if self.materials not in defaults.MATERIAL_MODES:
            raise ChocaffError(f"--materials must be one of {', '.join(defaults.MATERIAL_MODES)}, got {self.materials!r}")
        if self.distractor_labels not in DISTRACTOR_LABEL_MODES:
            raise ChocaffError(f"--distractor-labels must be one of {', '.join(DISTRACTOR_LABEL_MODES)}, "
                               f"got {self.distractor_labels!r}")

    def cycles_options(self) -> "CyclesOptions":
        from chocaff.render.cycles import CyclesOptions

        return self.cycles if self.cycles is not None else CyclesOptions()

    def to_json(self) -> dict[str, Any]:
        """The configuration as the dataset card records it (and the resume fingerprint hashes)."""
        d = asdict(self)
        for k in ("backgrounds", "objects", "grasps"):
            d[k] = None if d[k] is None else str(d[k])
        d["cycles"] = None if self.renderer == "raster" else self.cycles_options().to_json()
        return d


@dataclass(frozen=True)
class RunOptions:
    """How a run goes: none of these changes a byte of the output."""

    out: Path = Path(defaults.NEW_OUT)
    workers: int | None = defaults.WORKERS
    resume: bool = True
    progress: bool = True
    contact_sheet: bool = True
    executor: str = defaults.EXECUTOR  # local | ray (checked by the runner)
    ray_address: str | None = None
    strict: bool = False
    cycles_threads: int = defaults.CYCLES_THREADS  # per Blender process; 0: cores // workers (1 per Ray actor)

    def __post_init__(self) -> None:
        if self.workers is not None:
            from chocaff.core.limits import check_workers

            check_workers(self.workers, "--workers")
        if self.cycles_threads < 0:
            raise ChocaffError(f"--cycles-threads must not be negative, got {self.cycles_threads}")

    def blender_threads(self) -> int:
        """Threads per Blender process: as given, else the cores shared between the workers (Ray actors take 1)."""
        import os

        if self.cycles_threads:
            return self.cycles_threads
        if self.executor == "ray":
            return 1
        cores = os.cpu_count() or 1
        return max(1, cores // max(1, self.workers or cores))
