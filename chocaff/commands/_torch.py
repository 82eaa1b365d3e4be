"""Shared guard for the commands that need the [train] extra."""

from __future__ import annotations

from chocaff.core.errors import ChocaffError


def require_torch() -> None:
    """A one-line error instead of an ImportError traceback when torch/torchvision are missing."""
    try:
        import torch  # noqa: F401 - imported only to see that it is installed
        import torchvision  # noqa: F401 - (the same)
    except ImportError as exc:
        raise ChocaffError(f"this command needs the [train] extra ({exc.name} is not installed): "
                           "pip install 'chocaff[train]'") from None
