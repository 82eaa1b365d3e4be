"""`python -m chocaff ...`: the same command line as `chocaff ...` (for scripts that name their interpreter)."""

from chocaff.cli import main

main()
