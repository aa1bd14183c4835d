"""The ``varigain`` command's entry point: Ctrl-C at any moment gives one line, no traceback.

The command line imports NumPy, numba and the kernels before it can install its own signal
handling (:func:`varigain.cli.main`); an interrupt that arrives while they load would print
Python's traceback. This module imports nothing heavy itself and catches that one case.
"""

from __future__ import annotations

import signal
import sys


def main() -> int:
    """Run :func:`varigain.cli.main`, exit 130 with one line if interrupted before or after."""
    try:
        from varigain.cli import main as run

        return run()
    except KeyboardInterrupt:
        print("varigain: interrupted; no results were written", file=sys.stderr)
        return 128 + signal.SIGINT


if __name__ == "__main__":
    sys.exit(main())
