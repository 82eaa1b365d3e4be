"""chocaff: mixed-reality training data for affordance segmentation of hand-held containers."""

__version__ = "0.3.0"

from chocaff import _compat as _compat

_compat.install()  # 0.1's flat module names, deprecated (chocaff/_compat.py)
