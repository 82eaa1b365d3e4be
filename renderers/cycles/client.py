"""Driving Blender Cycles worker processes from chocaff's environment (numpy 2; no bpy here).

One `CyclesWorker` is one Blender process (`worker.py` under Blender's own Python 3.11),
started once per runner worker or Ray actor and reused for every frame it renders; each
frame is a folder holding `scene.json` + `meshes.npz` + images (`write_scene`), answered
by `out.npz`. A frame that fails inside Blender comes back as a `RendererError` naming the
frame folder and the worker goes on; a worker that died is restarted for the next frame.

Finding the environment (`find_blender_python`): $CHOCAFF_BLENDER_PYTHON (a Python with
bpy and OpenEXR), else the default environment `chocaff setup-cycles` builds, at
$CHOCAFF_CYCLES_ENV or ~/.cache/chocaff/cycles-env.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import subprocess
import sys
import threading
from pathlib import Path
from typing import IO, Any, Mapping

import numpy as np

from renderers.errors import RendererError

#: Seconds a Blender worker has to answer the start-up handshake (importing bpy takes a few seconds; a
#: cold disk, tens). An interpreter that never answers (hangs, or is not Blender's) is then stopped with
#: one line instead of hanging the run. $CHOCAFF_CYCLES_HANDSHAKE_S sets it.
HANDSHAKE_TIMEOUT_S = 120.0


def handshake_timeout() -> float:
    raw = os.environ.get("CHOCAFF_CYCLES_HANDSHAKE_S")
    if raw is None or not raw.strip():
        return HANDSHAKE_TIMEOUT_S
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not 0 < value < 86400:
        raise RendererError(f"CHOCAFF_CYCLES_HANDSHAKE_S must be seconds within 0..86400, got {raw!r}")
    return value


#: The pinned Blender build: Cycles output is bit-identical only for the same build (and CPU type).
BPY_REQUIREMENTS = ("bpy==5.0.1", "OpenEXR==3.5.3")
WORKER_SCRIPT = Path(__file__).with_name("worker.py")
PROTOCOL_VERSION = 2


def default_env_dir() -> Path:
    """Where `chocaff setup-cycles` puts Blender's Python environment unless told otherwise."""
    env = os.environ.get("CHOCAFF_CYCLES_ENV")
    if env:
        return Path(env).expanduser()
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "chocaff" / "cycles-env"


def env_python(env_dir: Path) -> Path:
    return Path(env_dir) / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def find_blender_python() -> Path | None:
    """The Python interpreter that has bpy, or None when no Cycles environment is set up."""
    explicit = os.environ.get("CHOCAFF_BLENDER_PYTHON")
    if explicit:
        p = Path(explicit).expanduser()
        return p if p.exists() else None
    p = env_python(default_env_dir())
    return p if p.exists() else None


def require_blender_python() -> Path:
    p = find_blender_python()
    if p is None:
        where = os.environ.get("CHOCAFF_BLENDER_PYTHON") or env_python(default_env_dir())
        raise RendererError("no Blender Python environment for --renderer cycles: run `chocaff setup-cycles` "
                            "(or set CHOCAFF_BLENDER_PYTHON to a Python 3.11 with bpy and OpenEXR)", where)
    return p


def check_blender_python(python: "str | Path | None" = None) -> dict[str, Any]:
    """Start a Blender worker once and shake hands (protocol, Blender version), then stop it: a run checks
    this before its first frame, so an interpreter that is not Blender's, prints garbage or hangs is one
    line up front rather than a failure (or a wait) per frame."""
    with CyclesWorker(python) as worker:
        return dict(worker.info)


def write_scene(frame_dir: "str | Path", spec: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                images: Mapping[str, np.ndarray]) -> Path:
    """One request folder: scene.json, meshes.npz (spec["meshes"]) and the images: sRGB uint8 RGB as PNG,
    linear float RGB (an environment map, named *.hdr) as Radiance HDR."""
    import cv2

    frame_dir = Path(frame_dir)
    frame_dir.mkdir(parents=True, exist_ok=True)
    np.savez(frame_dir / spec["meshes"], **arrays)  # type: ignore[arg-type]  # array names only (the stub fears a key named allow_pickle)
    for name, img in images.items():
        dtype = np.float32 if name.endswith(".hdr") else np.uint8
        if not cv2.imwrite(str(frame_dir / name), np.ascontiguousarray(np.asarray(img, dtype)[:, :, ::-1])):
            raise RendererError("cannot write an image for the Blender worker", frame_dir / name)
    (frame_dir / "scene.json").write_text(json.dumps(spec, sort_keys=True))
    return frame_dir


def _pump(stream, lines: "queue.Queue[str]") -> None:
    """Copy a worker's stdout lines onto a queue; "" when it closes (the worker exited)."""
    try:
        for line in iter(stream.readline, ""):
            lines.put(line)
    except (OSError, ValueError):
        pass
    lines.put("")


class CyclesWorker:
    """One Blender process answering render requests over a pipe (see worker.py for the protocol)."""

    def __init__(self, python: "str | Path | None" = None, *, log: "str | Path | None" = None) -> None:
        self.python = Path(python) if python is not None else require_blender_python()
        self.log_path = Path(log) if log is not None else None
        self._proc: subprocess.Popen | None = None
        self._lines: "queue.Queue[str]" = queue.Queue()
        self._log: IO[bytes] | int | None = None  # the log file or subprocess.DEVNULL
        self.info: dict[str, Any] = {}

    @property
    def pid(self) -> int | None:
        """The Blender process's id while it runs (benchmarks read its memory)."""
        return self._proc.pid if self._proc is not None and self._proc.poll() is None else None

    def start(self) -> dict[str, Any]:
        if self._proc is not None and self._proc.poll() is None:
            return self.info
        self._log = open(self.log_path, "ab") if self.log_path is not None else subprocess.DEVNULL
        env = {**os.environ, "PYTHONNOUSERSITE": "1"}
        env.pop("PYTHONPATH", None)  # chocaff's path (numpy 2) must not shadow Blender's numpy 1
        try:
            self._proc = subprocess.Popen([str(self.python), "-u", str(WORKER_SCRIPT)], stdin=subprocess.PIPE,
                                          stdout=subprocess.PIPE, stderr=self._log, env=env, text=True, bufsize=1)
        except OSError as exc:
            raise RendererError(f"cannot start the Blender worker ({exc})", self.python) from None
        # one reader thread per process: replies arrive on a queue, so a wait can time out
        self._lines = queue.Queue()
        threading.Thread(target=_pump, args=(self._proc.stdout, self._lines), daemon=True).start()
        self.info = self._ask({"cmd": "ping"}, where=self.python, timeout=handshake_timeout())
        if self.info.get("protocol") != PROTOCOL_VERSION:
            self.close()
            raise RendererError(f"Blender worker speaks protocol {self.info.get('protocol')}, expected "
                                f"{PROTOCOL_VERSION}", WORKER_SCRIPT)
        return self.info

    def _ask(self, request: Mapping[str, Any], *, where: "str | Path", timeout: "float | None" = None) -> dict[str, Any]:
        """Send one request, wait for its one-line JSON reply (at most `timeout` seconds when given).
        A worker that exits, stays silent past the timeout or answers with anything but a JSON object is
        stopped, and the frame (or the run's start) fails with one line naming the interpreter or frame."""
        proc = self._proc
        assert proc is not None and proc.stdin is not None and proc.stdout is not None
        cmd = request.get("cmd")
        log = f"; its log: {self.log_path}" if self.log_path is not None else ""
        try:
            proc.stdin.write(json.dumps(dict(request)) + "\n")
            proc.stdin.flush()
            line = self._lines.get(timeout=timeout)
        except (BrokenPipeError, OSError):
            line = ""
        except queue.Empty:
            self._stop()
            raise RendererError(f"the Blender worker did not answer {cmd} within {timeout:g} s (set "
                                f"CHOCAFF_CYCLES_HANDSHAKE_S to wait longer; is this Blender's Python?){log}",
                                where) from None
        if not line:
            code = proc.wait()
            self._proc = None
            raise RendererError(f"the Blender worker exited (status {code}) during {cmd}{log}", where)
        try:
            reply = json.loads(line)
        except (json.JSONDecodeError, RecursionError):
            reply = None
        if not isinstance(reply, dict):
            self._stop()
            raise RendererError(f"the Blender worker answered {cmd} with {line.strip()[:80]!r}, not chocaff's "
                                f"JSON protocol (is this Blender's Python with bpy?){log}", where)
        if not reply.get("ok"):
            raise RendererError(f"Cycles: {reply.get('error', 'unknown error')}", where)
        return reply

    def _stop(self) -> None:
        """Kill a worker that broke the protocol (its next request starts a fresh one)."""
        proc, self._proc = self._proc, None
        if proc is not None:
            with contextlib.suppress(OSError):
                proc.kill()
            proc.wait()

    def render(self, frame_dir: "str | Path") -> dict[str, np.ndarray]:
        """Render the scene in `frame_dir` (written by `write_scene`) -> {"rgba", "catcher", "index"} float32."""
        frame_dir = Path(frame_dir)
        self.start()
        out = frame_dir / "out.npz"
        self._ask({"cmd": "render", "scene": str(frame_dir / "scene.json"), "out": str(out)}, where=frame_dir)
        with np.load(out) as data:
            return {k: np.array(data[k]) for k in data.files}

    def close(self) -> None:
        """Ask the worker to quit; kill it if it does not within 10 s."""
        proc, self._proc = self._proc, None
        if proc is not None:
            try:
                if proc.poll() is None and proc.stdin is not None:
                    proc.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
                    proc.stdin.close()
                proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired, ValueError):
                proc.kill()
                proc.wait()
        if self._log is not None and not isinstance(self._log, int):  # an int: subprocess.DEVNULL
            self._log.close()
        self._log = None

    def __enter__(self) -> "CyclesWorker":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def create_env(env_dir: "str | Path", *, python: str = "python3.11", quiet: bool = True) -> Path:
    """Create (or complete) Blender's environment: a venv of Python 3.11 with the pinned bpy and OpenEXR.
    Idempotent: an environment whose Python already imports both is left alone. Returns its python."""
    env_dir = Path(env_dir)
    py = env_python(env_dir)
    if py.exists() and _has_bpy(py):
        return py
    try:
        subprocess.run([python, "-m", "venv", str(env_dir)], check=True)
        q = ["-q"] if quiet else []
        subprocess.run([str(py), "-m", "pip", "install", *q, *BPY_REQUIREMENTS], check=True)
    except FileNotFoundError:
        raise RendererError(f"{python} not found: bpy needs Python 3.11 (install python3.11)", python) from None
    except subprocess.CalledProcessError as exc:
        raise RendererError(f"building the Cycles environment failed ({exc})", env_dir) from None
    if not _has_bpy(py):
        raise RendererError("the environment was built but cannot import bpy and OpenEXR", env_dir)
    return py


def _has_bpy(py: Path) -> bool:
    env = {**os.environ, "PYTHONNOUSERSITE": "1"}
    env.pop("PYTHONPATH", None)
    r = subprocess.run([str(py), "-c", "import bpy, OpenEXR"], capture_output=True, env=env)
    return r.returncode == 0


if __name__ == "__main__":  # python -m renderers.cycles.client [ENV_DIR]: build the environment
    print(create_env(sys.argv[1] if len(sys.argv) > 1 else default_env_dir(), quiet=False))
