"""The ``varigain`` command's entry point: Ctrl-C at any moment gives one line, no traceback.

The command line imports NumPy, numba and the kernels before it can install its own signal
handling (:func:`varigain.app.cli.main`); an interrupt that arrives while they load would print
Python's traceback. This module imports nothing heavy itself and catches that case.

Two things the libraries do to an interrupt while they load, measured with a SIGINT at every
10 ms of the first second of ``varigain sweep``: one of them swallows it now and then (the
command then ran to its end and exited 0), and about a quarter of the interrupts that were
caught still ended the process by SIGINT at exit, after the line was printed (an interrupt in
the command's own later imports, too; :func:`_forget_unhandled_interrupt` says why). So the
signal is recorded here as well as raised, an import that swallowed it is still an
interrupt, and once the command has said it was interrupted, CPython's record of an
unhandled interrupt is cleared and a late SIGINT is ignored.
"""

from __future__ import annotations

import atexit
import os
import signal
import sys
import threading

#: The interrupts received before :func:`varigain.app.cli.main` took over the signal.
_SEEN: list[int] = []
#: The BLAS libraries' thread counts, set to one unless the user set them: the command's
#: linear algebra is on matrices of a dozen rows, too small to share, and OpenBLAS's idle
#: threads spin. Measured with ``perf`` on a warm ``varigain paper`` (this project's 2-core
#: machine): 15 % of all its CPU samples were OpenBLAS's threads waiting for work, and the
#: command's own process took 9.8-10.9 CPU-s with one thread against 12.7-13.2 s without.
ONE_THREAD = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _early(signum: int, _frame: object) -> None:
    _SEEN.append(signum)
    raise KeyboardInterrupt


def _interrupted() -> int:
    print("varigain: interrupted; no results were written", file=sys.stderr)
    return 128 + signal.SIGINT


def main() -> int:
    """Run :func:`varigain.app.cli.main`, exit 130 with one line if interrupted before or after."""
    signal.signal(signal.SIGINT, _early)
    for name in ONE_THREAD:  # before NumPy loads its BLAS, which reads them once
        os.environ.setdefault(name, "1")
    try:
        from varigain.app.cli import main as run

        if _SEEN:  # a library's import swallowed the KeyboardInterrupt
            raise KeyboardInterrupt
        code = run()
    except KeyboardInterrupt:
        code = _interrupted()
    # the command has ended and said how: an interrupt now (a late one, or one delivered again)
    # would only end the interpreter's finalisation by SIGINT
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if code == 128 + signal.SIGINT:
        _forget_unhandled_interrupt()
    return code


def _forget_unhandled_interrupt() -> None:
    """Clear CPython's "unhandled KeyboardInterrupt" flag, which this command has handled.

    CPython sets the flag whenever a KeyboardInterrupt leaves code run through its PyRun_*
    API, which some libraries use while they import, even when Python code further up then
    catches it; at exit, the flag turns the exit code into death by SIGINT. Running an empty
    string through the same API clears it (CPython resets it before it runs code that way).
    """
    import ctypes

    ctypes.pythonapi.PyRun_SimpleString(b"")


def command() -> None:
    """The console script: :func:`main`, then the process ends without the interpreter's teardown.

    CPython's finalisation frees every object one by one, numba's compiled libraries among
    them. Measured on this project's 2-core machine after a warm ``varigain paper
    --no-checks``: 0.41-0.53 s from the last exit handler to the process's end, against
    0.03 s when it ends here. The command's files are all closed by then. The exit handlers
    (``atexit``, which ends multiprocessing's children and runs ``weakref.finalize``'s) still
    run, and the standard streams are flushed, as a normal exit does. A thread of the command
    still running when it returns gets the normal exit, which waits for it.
    """
    code = main()
    if any(t.is_alive() and not t.daemon for t in threading.enumerate()
           if t is not threading.main_thread()):  # fmt: skip
        sys.exit(code)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # closed by the reader (`| head`), or by the program
            pass
    os._exit(code)


if __name__ == "__main__":
    command()
