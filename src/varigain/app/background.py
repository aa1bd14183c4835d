"""Jobs of a run that go on beside the main runs and the compiled checks.

:func:`beside` runs a job in a thread: right for compiled code, which releases the GIL, and
for a job that must share the run's objects. :func:`apart` runs a check in a forked process
of its own: right for a check that is Python through and through, such as TSID's peer, whose
QP loop held the GIL against the design's certificate in a thread, and whose kernels compiled
one after the other with the loop's. Forked from a process with no other thread, the child
has the run's experiment without pickling it; it sends its progress lines and its result
back through a pipe.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable
from typing import Any

from varigain.errors import VarigainError
from varigain.scenario import Experiment

Progress = Callable[[str], None]
Check = Callable[[Experiment, Progress], dict[str, Any]]


def beside(job: Callable[[], Any]) -> Callable[[], Any]:
    """Start ``job`` in a daemon thread; returns the call that waits for its result.

    A daemon, so that an interrupt of the command does not wait for the job to finish (a
    pool's worker would be joined at exit: 12 s of TSID's loop after a Ctrl-C).
    """
    box: list[Any] = []
    thread = threading.Thread(target=lambda: box.append(job()), daemon=True)
    thread.start()

    def result() -> Any:
        thread.join()
        return box[0]

    return result


class CheckFailed(VarigainError):
    """A check that ran apart raised; the message is what the run's report says of it."""


def can_fork() -> bool:
    """Whether :func:`apart` may fork here: Linux, two cores or more, no thread but this one.

    A fork copies only the calling thread: a lock another thread holds would stay locked in
    the child for ever. On one core a process apart would only take turns with the run.
    """
    return (sys.platform.startswith("linux") and (os.cpu_count() or 1) > 1
            and threading.active_count() == 1)  # fmt: skip


class Apart:
    """A check running in a forked daemon process (:func:`apart`)."""

    def __init__(self, check: Check, exp: Experiment, progress: Progress) -> None:
        """Fork the child and a thread that relays its progress lines; :func:`can_fork`."""
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        self._receive, send = ctx.Pipe(duplex=False)
        self._child = ctx.Process(target=_child, args=(check, exp, send), daemon=True)
        self._child.start()
        send.close()  # the child's end: the parent's copy would keep the pipe open for ever
        self._box: list[tuple[str, Any]] = []
        self._progress = progress
        self._reader = threading.Thread(target=self._relay, daemon=True)
        self._reader.start()

    def _relay(self) -> None:
        while True:
            try:
                kind, payload = self._receive.recv()
            except (EOFError, OSError):
                return
            if kind != "say":
                self._box.append((kind, payload))
                return
            self._progress(payload)

    def result(self) -> dict[str, Any]:
        """Wait for the check; :class:`CheckFailed` with its error, or if it left none."""
        self._reader.join()
        self._child.join()
        self._receive.close()
        if not self._box:
            raise CheckFailed(
                f"its process ended without a result (exit code {self._child.exitcode})"
            )
        kind, payload = self._box[0]
        if kind == "error":
            raise CheckFailed(payload)
        return payload

    def stop(self) -> None:
        """End the child if it still runs (the run failed before it needed the result)."""
        if self._child.is_alive():
            self._child.terminate()
        self._child.join()


def apart(check: Check, exp: Experiment, progress: Progress) -> Apart:
    """Start ``check(exp, ...)`` in a forked daemon process (:func:`can_fork` must hold).

    Its progress lines reach ``progress`` as they come; :meth:`Apart.result` waits for what
    it returns.
    """
    return Apart(check, exp, progress)


def _child(check: Check, exp: Experiment, send: Any) -> None:
    # the parent handles an interrupt (it ends its daemon children on the way out), and its
    # handlers of SIGTERM and SIGHUP are the command's: the child just ends (:meth:`stop`)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)
    try:
        out: tuple[str, Any] = ("ok", check(exp, lambda line: send.send(("say", line))))
    except Exception as exc:  # the report names it, as a check's in a thread
        out = ("error", str(exc) if isinstance(exc, VarigainError)
               else f"{type(exc).__name__}: {exc}")  # fmt: skip
    send.send(out)
    send.close()
