"""Suite-wide rules. With CI=true a test skipped for a missing extra fails the run.

Tests that need an extra (torch, ray, datasets) or a GL library skip where it is missing, which is right on a
developer's machine and wrong in CI: a CI image without the extra would report green while testing nothing
of it. So under CI (the CI variable true/1/yes, as GitHub Actions, GitLab and `.ci/run` set it) a skip whose
reason says something is not installed -- `pytest.importorskip` ("could not import ..."), "No module named",
"needs the [x] extra", a missing GL/OpenGL library -- is reported as a failure naming that reason, at
collection (a module-level skip) or in a test. Skips for what a machine cannot do (mount a tmpfs without
root) stay skips; expected failures (xfail) are unaffected.
"""

from __future__ import annotations

import os
import re

import pytest

MISSING_EXTRA = re.compile(r"could not import|no module named|needs the \[|\bextras?\b|\bGL library|OpenGL", re.I)


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def _reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:  # (file, line, "Skipped: reason")
        return str(longrepr[2])
    return str(longrepr)


def _fail_if_missing_extra(report, where: str) -> None:
    reason = _reason(report)
    if in_ci() and MISSING_EXTRA.search(reason):
        report.outcome = "failed"
        report.longrepr = f"skipped {where} with CI=true (a missing extra must fail in CI): {reason}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and not hasattr(report, "wasxfail"):
        _fail_if_missing_extra(report, "test")


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    outcome = yield
    report = outcome.get_result()
    if report.skipped:
        _fail_if_missing_extra(report, "at collection")


def pytest_configure(config) -> None:
    """Import torch (with torchvision, which loads triton) before any test opens a GL context.

    Mesa's llvmpipe and triton each bring their own LLVM; when triton is first loaded into a process that
    already holds an llvmpipe context, the process dies with a segmentation fault (seen here: a suite that
    rendered, then imported torchvision). Loaded in this order both work, so the suite's outcome cannot
    depend on which test runs first. chocaff itself never mixes them in one process (rendering and
    training are separate commands).
    """
    try:
        import torch  # noqa: F401 - imported for its load order (docstring)
        import torchvision  # noqa: F401 - (the same)
    except ImportError:
        pass  # the [train] extra is missing: its tests skip (and fail under CI=true)


_SESSION: dict[str, int] = {}


def pytest_sessionfinish(session, exitstatus) -> None:
    _SESSION["status"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config) -> None:
    """End the test process without the C-level teardown: Python's exit handlers run (pytest's temp-dir
    cleanup; `renderers.platform.close_all`, which closes every renderer still open), then os._exit.

    The same two LLVMs as above: once both are loaded, each one's static destructors run at process exit,
    and CI saw a run whose every test had passed end with exit status 139 (a crash after the summary; not
    reproduced on the development machine). Only this process holds both (see pytest_configure); chocaff's
    own commands exit normally, and a subprocess test checks that one leaving its renderers open exits 0."""
    if "status" not in _SESSION or os.environ.get("CHOCAFF_TESTS_FULL_EXIT"):
        return
    import atexit
    import sys

    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_SESSION["status"])
