"""The controller one sample at a time, for users who run their own loop or drive hardware.

:class:`ControllerStep` builds, at construction, the very bundles the simulation loop runs
on (the controller's model, task and law, the reference, the model's terms and the law's
work; :class:`varigain.bundles.StepData`) and lays them out in flat buffers
(:mod:`varigain.sim.flat`). Each :meth:`ControllerStep.step` is then one call into a compiled
kernel that views the buffers as those bundles, evaluates the model, the trajectory and the
law of :mod:`varigain.control.law` (the very functions the simulation loop runs) and advances
the impedance filter, without allocating. (The bundles themselves cannot be passed: numba
unboxes each of their arrays on every call, measured 7.0 us per call for 40 arrays, against
0.6 us for three buffers.)
"""

from __future__ import annotations

import numpy as np

from varigain.bundles import ControlData, LawWork, ModelTerms, ReferenceData, StepData, StepState
from varigain.control import law, room
from varigain.control.controller import Controller
from varigain.dynamics import kernels
from varigain.errors import ConfigError, SimulationError, SingularityError
from varigain.robots import SerialChain
from varigain.sim import flat
from varigain.sim.forms import loop_module
from varigain.sim.loop import BAD_SHAPE, TORQUE_NOT_FINITE
from varigain.systems import System
from varigain.trajectories import Trajectory


def step_data(robot: SerialChain, controller: Controller, trajectory: Trajectory, dt: float,
              posture: np.ndarray) -> StepData:  # fmt: skip
    """The step's bundle: the loop's controller and reference bundles, and zeroed work.

    Args:
        robot: the model the controller inverts.
        controller: its task, gains, impedance and law.
        trajectory: the desired path.
        dt: the control period [s].
        posture: a redundant arm's null-space posture where the controller gives none [rad].
    """
    task = controller.task_of(robot)
    n, m = robot.dof, task.dimension
    disc = controller.impedance.discretise(dt)
    law_data = controller.law_data(robot, dt, posture)
    control = ControlData(robot.kernel_data(), task.data(), True, law_data, disc.phi,
                          disc.gamma)  # fmt: skip
    na = n if isinstance(robot, System) and robot.functions.actuated else 0  # its G(q)
    terms = ModelTerms(np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(m),
                       np.zeros((m, n)), np.zeros(m), np.zeros((3, 3)),
                       np.zeros((na, na)))  # fmt: skip
    work = LawWork(n, m, np.zeros((n, 2 * n)), np.zeros((law.SCRATCH_SLOTS, n, n)),
                   np.zeros((n, m)), np.zeros(n), np.zeros((law.CART_ROWS, m)), np.zeros(n),
                   controller.initial_law_state())  # fmt: skip
    state = StepState(np.zeros(2 * m), np.zeros((room.STATE_ROWS, m)), np.zeros((3, m)),
                      np.zeros(m), np.zeros(5 * m), np.zeros(kernels.STRIDE * n))  # fmt: skip
    return StepData(control, ReferenceData(trajectory.kind, trajectory.params), terms, work,
                    state)  # fmt: skip


class ControllerStep:
    """The paper's controller as a sampled-data block: ``tau = step(t, q, qd, f_m)``.

    For a system beyond arms (:mod:`varigain.systems`) the block returns its inputs
    u = G(q)^-1 tau, in the inputs' units, before any limit (the plant's limits clip them).

    Args:
        robot: the model the controller inverts: an arm, or a system.
        controller: its task (:attr:`varigain.control.controller.Controller.task`), gains and
            impedance.
        trajectory: the desired trajectory x_d(t).
        control_period: the sample time dt [s] the impedance filter is discretised for; call
            :meth:`step` once per period.
        max_condition: :meth:`step` raises when cond_F(J) exceeds it.
        start: the null-space posture of a redundant arm when neither the controller nor the
            robot gives one (:mod:`varigain.control.posture`) [rad]; None: the middle of the
            joint limits.
    """

    def __init__(
        self,
        robot: SerialChain,
        controller: Controller,
        trajectory: Trajectory,
        control_period: float = 1e-3,
        max_condition: float = 1e6,
        start: np.ndarray | None = None,
    ) -> None:
        """Pack the data and allocate every buffer once."""
        if not np.isfinite(control_period) or control_period <= 0:
            raise ConfigError(
                f"control_period must be a finite number > 0 s; got {control_period!r}"
            )
        self.robot = robot
        task = controller.task_of(robot)
        self.n, self.m = robot.dof, task.dimension
        self.max_condition = float(max_condition)
        #: cond_F(J) of the last :meth:`step` (NaN before the first), which a
        #: SingularityError's message and the external loop's stop message give
        self.condition = float("nan")
        start = robot.home if start is None else start
        self._flat = flat.flatten(step_data(robot, controller, trajectory, control_period, start))
        self._initial_law_state = controller.initial_law_state()
        self._kernel = loop_module("auto", robot, robot, task).controller_step
        self._buffers = (self._flat.floats, self._flat.ints, self._flat.table)
        views = self._flat.views
        self.tau = views.work.tau
        self.cart = views.work.cart
        self.reset()
        # compile (or load) the kernel for float64 C arrays, the only types it is given, then
        # forbid other signatures: any other argument raises TypeError at dispatch, for free,
        # and step() converts or explains it instead of numba compiling or failing on it
        floats, ints, table = self._buffers
        # at the model's home state: a system's model may not hold at q = 0 (a gap of zero)
        home = np.ascontiguousarray(robot.home, dtype=np.float64)
        self._kernel(floats.copy(), ints, table, 0.0, home, np.zeros(self.n),
                     np.zeros(self.m))  # fmt: skip
        self._kernel.disable_compile()
        self.reset()

    def reset(self) -> None:
        """Forget the impedance filter's state (x_a = xd_a = 0), as at construction.

        Call it when the controller starts a new run, or after the robot stood still under
        another controller: the filter otherwise continues from the last accepted sample.
        """
        views = self._flat.views
        for bundle in (views.terms, views.work, views.state):
            for value in bundle:
                if isinstance(value, np.ndarray):
                    value[...] = 0.0
        views.work.rule[...] = self._initial_law_state

    def step(self, t: float, q: np.ndarray, qd: np.ndarray, force: np.ndarray) -> np.ndarray:
        """Commanded joint torque [N m] (a system's inputs u) at ``t`` [s] from the measured state.

        float64 arrays are used as they are (the fast path); lists, integers and other real
        arrays are converted. The returned array is a buffer of this object, overwritten by
        the next call: copy it to keep it. Task-space quantities of the sample are in
        :attr:`cart` (rows as in :mod:`varigain.control.law`).

        Args:
            t: the sample's time [s].
            q: the measured joint positions (n,) [rad].
            qd: the measured joint velocities (n,) [rad/s].
            force: the measured contact force (m,) [N].

        Raises:
            ConfigError: (a ValueError) an argument of the wrong shape or type, or not finite;
                the controller's state is then as it was before the call.
            SingularityError: cond_F(J) exceeds ``max_condition`` (or J is singular).
            SimulationError: the torque came out non-finite for finite inputs (a model that
                overflows there); the controller's state is as it was.
        """
        try:
            cond = self._kernel(*self._buffers, t, q, qd, force)
        except TypeError:  # not float64 C arrays or a real t: convert, or say what is wrong
            t, q, qd, force = self._convert(t, q, qd, force)
            cond = self._kernel(*self._buffers, t, q, qd, force)
        self.condition = cond
        if 0.0 <= cond <= self.max_condition:
            return self.tau
        if cond == TORQUE_NOT_FINITE:
            raise SimulationError(
                f"step(): the commanded torque at t = {t} s is not finite ({self.tau.tolist()} "
                "N m) for finite inputs; the controller's state is as it was before the call"
            )
        if cond < 0.0:
            raise self._refusal(cond, t, (q, qd, force))
        raise SingularityError(
            f"task Jacobian is near-singular at t = {t} s: condition number {cond:.3g} "
            f"exceeds the threshold {self.max_condition:.3g}"
        )

    def _convert(
        self, t: object, q: object, qd: object, force: object
    ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        if isinstance(t, bool) or not isinstance(t, int | float | np.integer | np.floating):
            raise ConfigError(f"step(): t must be a real number [s]; got {type(t).__name__}")
        arrays = []
        for name, value, size in (("q", q, self.n), ("qd", qd, self.n), ("force", force, self.m)):
            arr = np.asarray(value) if not isinstance(value, str | bytes) else None
            if arr is None or arr.dtype.kind not in "iuf":
                kind = type(value).__name__ if arr is None else f"{arr.dtype} array"
                raise ConfigError(
                    f"step(): {name} must be real numbers, shape ({size},); got {kind}"
                )
            if arr.shape != (size,):
                raise ConfigError(
                    f"step(): {name} must have shape ({size},); got shape {arr.shape}"
                )
            arrays.append(np.ascontiguousarray(arr, dtype=np.float64))
        return float(t), arrays[0], arrays[1], arrays[2]

    def _refusal(self, code: float, t: float, arrays: tuple[np.ndarray, ...]) -> ConfigError:
        """The error for float64 inputs the kernel refused (BAD_SHAPE or NOT_FINITE)."""
        named = list(zip(("q", "qd", "force"), arrays, (self.n, self.n, self.m), strict=True))
        if code == BAD_SHAPE:
            for name, arr, size in named:
                if arr.shape != (size,):
                    return ConfigError(
                        f"step(): {name} must have shape ({size},); got shape {arr.shape}"
                    )
        if not np.isfinite(t):
            return ConfigError(f"step(): t must be finite; got {t!r}; the controller's state "
                               "is unchanged")  # fmt: skip
        for name, arr, _ in named:
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                return ConfigError(
                    f"step(): {name}[{int(bad[0])}] is {arr[bad[0]]}, not a finite number; "
                    "the controller's state is unchanged"
                )
        raise AssertionError(f"controller_step refused finite inputs of the right shapes ({code})")
