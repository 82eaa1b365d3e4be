"""Frames over worker processes or Ray, one job per module:

- `driver`: `run_frames`, the entry point (resume, failures, the run's files);
- `records`: `FrameJob`, `FrameOutcome`, `Failure`, `RunResult`;
- `seeds`: `frame_rng`; `shards`: `parse_indices`, frame order, chunks;
- `journal`: the resume journal and its verification; `lock`: the output-folder lock;
- `attempt`: one frame, exceptions turned into its Failure; `disk`: a full disk;
- `local`: this process or spawned workers; `ray_pool`: Ray actors;
- `progress`, `signals`: the bar, and stopping on SIGINT/SIGTERM.

`chocaff.runner` was a module before 0.2 and `chocaff.runner.engine` held all of
this in 0.2; both names still resolve, with a DeprecationWarning naming the new
module, for one release (chocaff/_compat.py).
"""

from chocaff._compat import SPLIT, moved

__getattr__ = moved(__name__, *SPLIT["chocaff.runner.engine"])
