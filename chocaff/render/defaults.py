"""Default values of `chocaff render`, in one place.

The CLI (which must import nothing heavy so `--help` stays fast) and the run
configurations (`RenderConfig`, `RunOptions`, `ChocRenderConfig`) both read them here, so a
default cannot differ between `chocaff render` and the Python API.
"""

from __future__ import annotations

#: Both modes.
WORKERS: int | None = None  # None: every core (local) or the cluster's CPUs (Ray)
GL_PLATFORM = "auto"
EXECUTOR = "local"

#: `render --choc`.
CHOC_PROTOCOL = "choc_aff"
QC_THRESHOLD = 0.8  # frames whose rendered-vs-CHOC object IoU is below this are listed in the report
ALIGNMENT = "choc"  # the grasp alignment-angle convention of CHOC's renderer

#: New data (no --choc).
NEW_OUT = "chocaff-data"
NEW_PROTOCOL = "default"
SEED = 0
FRAMES_PER_PAIR = 2
TABLE_TOP_FRACTION = 0.25
MAX_CLIP = 0.0
RANDOMISE = True

#: New data: the RGB backend (chocaff.render.cycles) and Cycles' settings.
RENDERERS = ("raster", "cycles", "hybrid")  # hybrid: Cycles only for frames with a glass object
RENDERER = "raster"
CYCLES_SAMPLES = 16  # 16 spp + denoising is visually converged on object and arm (benchmarks/bench_cycles.py)
CYCLES_DENOISE = True
CYCLES_DEVICE = "CPU"
CYCLES_THREADS = 0  # 0: cores // workers per Blender process (1 per Ray actor)
TABLECLOTH = True  # backgrounds whose support surface is "virtual" (rooms) get a table on the plane (chocaff.scene.tables)
TABLE_PATTERNS = 0.0  # share of those tables that are strong-pattern cloths (checks, stripes, dots) instead
DISTRACTORS = True  # ... and 0-3 everyday objects standing on that plane (never touching the object or arm)
DISTRACTOR_LABELS = "background"  # other containers standing there: background, or their own 1/2 in `label` ("affordance")
SECOND_HAND = True  # ... and, in some frames, a second arm resting on that plane (class arm, CHOC mask 200)

#: New data: what a container is drawn with (chocaff.render.describe): auto (a scan's own texture where its USD
#: carries one, else its USD material), scan (the same, and a texture that is missing is an error), random (a
#: per-frame material, textures ignored: chocaff.scene.random_material).
MATERIAL_MODES = ("auto", "scan", "random")
MATERIALS = "auto"

#: The RGB look of new frames (chocaff.scene.look): environment light, plane shadows, camera effects.
LIGHT = "environment"
SHADOWS = True
CAMERA_EFFECTS = "all"
SLEEVES = True  # some frames' arms wear a sleeve of random cloth (chocaff.scene.skin), part of the arm class
