"""The package's own errors: one root, one child per kind of failure.

The command line maps them to exit codes: :class:`ConfigError`, :class:`OutputError`,
:class:`ResultFileError` and their children are bad input (exit 2), :class:`SimulationError` is
a run that failed (exit 3).
"""

from __future__ import annotations


class VarigainError(Exception):
    """Root of every error this package raises on purpose."""


class ConfigError(VarigainError, ValueError):
    """A parameter, scenario value or command-line argument is not acceptable.

    The message names the argument (or the scenario key path), what was expected and what came.
    """


class UnreachableError(ConfigError):
    """A Cartesian point lies outside the reach of the arm."""


class ModelError(ConfigError):
    """A user's model of a system (:mod:`varigain.systems`) is not usable.

    The message names the function and what failed: a wrong shape, a value that is not
    finite, an inertia that is not symmetric positive definite, code numba cannot compile.
    """


class OutputError(VarigainError):
    """A results folder cannot be written, or may not be replaced; the message says why."""


class ResultFileError(VarigainError, ValueError):
    """A file is not a readable varigain Result; the message names the file and the fault."""


class SingularityError(VarigainError):
    """The task Jacobian is too badly conditioned to invert."""


class SimulationError(VarigainError):
    """A simulation stopped before its horizon (non-finite state, singularity, joint limit).

    Attributes:
        result: what was simulated up to the failure, marked incomplete, or ``None``.
    """

    def __init__(self, message: str, result: object | None = None) -> None:
        """Keep the partial result beside the message."""
        super().__init__(message)
        self.result = result
