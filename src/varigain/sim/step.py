"""The controller one sample at a time, for users who run their own loop or drive hardware.

:class:`ControllerStep` packs everything the control law needs once, at construction: the
vectors into one flat buffer whose layout (offset and size per named slot) is computed from
their declared sizes, the matrices into a stack of named slots. Each
:meth:`ControllerStep.step` is then one call into a compiled kernel that evaluates the model,
the trajectory and the law of :mod:`varigain.control.law` (the very functions the simulation
loop runs) and advances the impedance filter, without allocating. (Named tuples of arrays
would be cleaner still, but numba unboxes each array on every call: measured 2.3 us per call
for 14 arrays, against 0.32 us for the packed buffers.)
"""

from __future__ import annotations

import numpy as np

from varigain.control import law, room
from varigain.control.controller import Controller, posture_rows
from varigain.dynamics import kernels
from varigain.errors import ConfigError, SimulationError, SingularityError
from varigain.robots import SerialChain
from varigain.sim import loop
from varigain.sim.loop import BAD_SHAPE, CART, LAW, M_, TORQUE_NOT_FINITE
from varigain.sim.simulate import loop_module
from varigain.trajectories import Trajectory


def _shapes(n: int, m: int) -> list[tuple[int, int]]:
    law_state = (room.STATE_ROWS, m)
    return [(n, 13), (n, 3), (3, m), (m, m), (m, m), (m, m), (m, m), (2 * m, 2 * m), (2 * m, m),
            (4, n), (3, 3), (room.AXIS_ROWS, m), (room.DRIVE_ROWS, n), (n, n), (m, n), (3, 3),
            (n, 2 * n), *[(n, n)] * law.SCRATCH_SLOTS, (n, m), (law.CART_ROWS, m), (3, m),
            law_state, law_state]  # fmt: skip


def vector_sizes(n: int, m: int, trajectory_params: int, bound: int) -> dict[int, int]:
    """The size of each of the single step's vectors, by slot (``loop.V_HEAD`` ..)."""
    return {
        loop.V_HEAD: loop.STEP_HEADER, loop.V_MASS: n, loop.V_INERTIA: 9 * n,
        loop.V_ARMATURE: n, loop.V_GRAVITY: 3, loop.V_TOOL: 3, loop.V_TRAJ: trajectory_params,
        loop.V_BOUND: bound, loop.V_FD: m, loop.V_IMP: 2 * m, loop.V_SCRATCH: 5 * m,
        loop.V_FI: m,
        loop.V_WS: kernels.STRIDE * n, loop.V_C: n, loop.V_G: n, loop.V_P: m, loop.V_JDQD: m,
        loop.V_Y: n, loop.V_TAU: n,
    }  # fmt: skip


def vector_table(sizes: dict[int, int]) -> np.ndarray:
    """(offset, size) per slot, the slots laid out one after the other in slot order."""
    if sorted(sizes) != list(range(loop.STEP_VECTORS)):
        raise AssertionError(
            f"the step's vector slots {sorted(sizes)} are not 0..{loop.STEP_VECTORS - 1}"
        )
    table = np.zeros((loop.STEP_VECTORS, 2), dtype=np.int64)
    offset = 0
    for slot in range(loop.STEP_VECTORS):
        table[slot] = (offset, sizes[slot])
        offset += sizes[slot]
    return table


#: The slots whose vectors are constants (packed once); the others are the state and scratch.
_CONSTANTS = ("V_HEAD", "V_MASS", "V_INERTIA", "V_ARMATURE", "V_GRAVITY", "V_TOOL", "V_TRAJ",
              "V_BOUND", "V_FD")  # fmt: skip


def _pack(
    robot: SerialChain,
    controller: Controller,
    trajectory: Trajectory,
    dt: float,
    fallback_posture: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The flat vectors (constants, state, scratch), their table and the stack of matrices.

    Matrices live in one 3-D array, each in the top-left corner of its slot, so that the
    kernel takes them as slices (free) rather than reshapes of a flat buffer.
    """
    n, m = robot.dof, len(robot.task_axes)
    disc = controller.impedance.discretise(dt)
    g = controller.gains
    joints, mass, com, inertia, armature, gravity, tool = robot.kernel_args()
    follows, room_axes, room_drives, *rule = controller.room_fields(robot, dt)
    head = [n, m, g.kind, g.shape_code, trajectory.kind, float(controller.force_feedforward),
            trajectory.params.size, robot.task.kind, float(follows), *rule]  # fmt: skip
    table = vector_table(vector_sizes(n, m, trajectory.params.size, disc.bound.size))
    vec = np.zeros(int(table[:, 1].sum()))
    for name, value in zip(_CONSTANTS, (head, mass, np.ravel(inertia), armature, gravity, tool,
                                        trajectory.params, disc.bound, disc.force_target),
                           strict=True):  # fmt: skip
        start, size = table[getattr(loop, name)]
        vec[start : start + size] = np.asarray(value, dtype=float)
    shapes = _shapes(n, m)
    if len(shapes) != sum(loop.MATRIX_SLOTS.values()):
        raise AssertionError("the step's matrix shapes do not match loop.MATRIX_SLOTS")
    mats = np.zeros((len(shapes), max(r for r, _ in shapes), max(c for _, c in shapes)))
    posture = posture_rows(controller, robot, fallback_posture)
    constants = (
        joints,
        com,
        g.params,
        *disc.maps,
        disc.phi,
        disc.gamma,
        posture,
        robot.task.data().frame,
        room_axes,
        room_drives,
    )
    for slot, value in enumerate(constants):
        mats[slot, : value.shape[0], : value.shape[1]] = value
    return vec, table, mats


class ControllerStep:
    """The paper's controller as a sampled-data block: ``tau = step(t, q, qd, f_m)``.

    Args:
        robot: the model the controller inverts.
        controller: gains and impedance.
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
        self.n, self.m = robot.dof, len(robot.task_axes)
        self.max_condition = float(max_condition)
        #: cond_F(J) of the last :meth:`step` (NaN before the first), which a
        #: SingularityError's message and the external loop's stop message give
        self.condition = float("nan")
        self._vec, self._table, self._mats = _pack(
            robot, controller, trajectory, control_period, robot.home if start is None else start
        )
        self._rows = robot.task.data().rows
        self._initial_law_state = controller.initial_law_state()
        self._kernel = loop_module("auto", robot, robot).controller_step
        tau_at, size = self._table[loop.V_TAU]
        self.tau = self._vec[tau_at : tau_at + size]
        self.cart = self._mats[CART, : law.CART_ROWS, : self.m]
        self._state_from = int(self._table[loop.V_IMP, 0])  # the state and scratch follow
        self.reset()
        # compile (or load) the kernel for float64 C arrays, the only types it is given, then
        # forbid other signatures: any other argument raises TypeError at dispatch, for free,
        # and step() converts or explains it instead of numba compiling or failing on it
        self._kernel(self._vec.copy(), self._table, self._mats.copy(), self._rows, 0.0,
                     np.zeros(self.n), np.zeros(self.n), np.zeros(self.m))  # fmt: skip
        self._kernel.disable_compile()
        self.reset()

    def reset(self) -> None:
        """Forget the impedance filter's state (x_a = xd_a = 0), as at construction.

        Call it when the controller starts a new run, or after the robot stood still under
        another controller: the filter otherwise continues from the last accepted sample.
        """
        self._vec[self._state_from :] = 0.0
        self._mats[M_:] = 0.0
        self._mats[LAW, : room.STATE_ROWS, : self.m] = self._initial_law_state

    def step(self, t: float, q: np.ndarray, qd: np.ndarray, force: np.ndarray) -> np.ndarray:
        """Commanded joint torque [N m] at time ``t`` [s] from the measured state and force.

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
            cond = self._kernel(self._vec, self._table, self._mats, self._rows, t, q, qd, force)
        except TypeError:  # not float64 C arrays or a real t: convert, or say what is wrong
            t, q, qd, force = self._convert(t, q, qd, force)
            cond = self._kernel(self._vec, self._table, self._mats, self._rows, t, q, qd, force)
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
