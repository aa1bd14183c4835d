"""The compiled loop's interface: one named bundle per concern in, a status out.

The loop (:func:`varigain.sim.loop.run_loop`) takes seven arguments, each a named tuple of arrays
and scalars that numba compiles as a struct (fields are free to read, and a bundle of the same
field types never triggers a new compilation): the plant (what the robot really is), the
controller (what it knows and does), the reference, the integrator, the state it carries, the
window of samples to run and the records. The kernels inside it take bundles too: the model
terms at a state (:class:`ModelTerms`), the law's work arrays (:class:`LawWork`), the drives'
outputs (:class:`DriveOutput`), so that none takes more than eight arguments.
:mod:`varigain.sim.simulate` builds them from the frozen parameter classes; nothing computes an
offset by hand. The controller's model and the plant's
are separate bundles, so a plant can differ from what the controller inverts (a payload, other
link masses).
"""

from __future__ import annotations

from enum import IntEnum
from typing import Annotated, NamedTuple

import numpy as np

#: Arrays by their number of dimensions (and dtype, float64 unless given): what
#: :mod:`varigain.sim.flat` reads to lay a bundle out in one buffer and to view it back.
Vector = Annotated[np.ndarray, 1]
Matrix = Annotated[np.ndarray, 2]
Stack = Annotated[np.ndarray, 3]
Indices = Annotated[np.ndarray, 1, np.int64]


class ChainData(NamedTuple):
    """A serial chain as :func:`varigain.dynamics.kernels.chain_terms` reads it (units there)."""

    joints: Matrix
    mass: Vector
    com: Matrix
    inertia: Stack
    armature: Vector
    gravity: Vector
    tool: Vector


class SystemData(NamedTuple):
    """A user's system as its compiled loop reads it (:mod:`varigain.systems`): its parameters.

    In the place of :class:`ChainData` in the plant's and the controller's bundles; the loop
    compiled for the system passes it to the user's functions.
    """

    params: Vector


#: Task kind codes of :attr:`TaskData.kind` (:mod:`varigain.tasks`).
POSITION, POSE = 0, 1


class TaskData(NamedTuple):
    """A task as the kernels read it (:mod:`varigain.tasks`)."""

    kind: int  # POSITION or POSE
    rows: Indices  # (m,) int64: 0-2 base-frame position, 3-5 orientation (a pose's last)
    frame: Matrix  # (3, 3) the task frame R_f of a pose's orientation rows


class ModelTerms(NamedTuple):
    """The model's terms at one state, filled by :func:`varigain.dynamics.kernels.chain_terms`."""

    M: Matrix  # (n, n) joint inertia [kg m^2]
    c: Vector  # (n,) C(q, qd) qd [N m]
    g: Vector  # (n,) gravity torque [N m]
    p: Vector  # (m,) task position [m] (a pose's orientation rows: 0, see R)
    J: Matrix  # (m, n) task Jacobian [m/rad; orientation rows 1]
    jdqd: Vector  # (m,) Jdot qd [m/s^2; orientation rows rad/s^2]
    R: Matrix  # (3, 3) the tool's orientation in the task frame, R_f^T R (a pose's only)
    # (n, n) a system's actuation map G(q) (M qdd + h = G u, varigain.systems) [-]; (0, 0)
    # for an arm, whose drives deliver the joint torques, and for a system without one
    G: Matrix


class LawWork(NamedTuple):
    """The control law's sizes, scratch and outputs (:func:`varigain.control.law.control_sample`).

    The sizes are the loop's: constants where it is compiled for a robot, so that the law's
    loops unroll (measured on the Panda: 5.1 against 3.4 us per sample with the law's other
    changes of that commit).
    """

    n: int  # joints
    m: int  # task rows
    lu: Matrix  # (n, 2n): the elimination of a square J's inverse
    scratch: Stack  # (law.SCRATCH_SLOTS, n, n): the redundant law's matrices and vectors
    Jinv: Matrix  # (n, m) J^-1 or the generalised inverse
    y: Vector  # (n,) the joint acceleration the law asks for [rad/s^2]
    cart: Matrix  # (CART_ROWS, m) out: the task-space quantities
    tau: Vector  # (n,) out: the commanded joint torque [N m]
    rule: Matrix  # (room.STATE_ROWS, m): the drives law's state (LoopState.law), in place


class DriveOutput(NamedTuple):
    """What the drives deliver (:func:`varigain.plant.drives.drive_output`), per joint."""

    tau: np.ndarray  # delivered torque [N m]
    voltage: np.ndarray  # armature voltage [V]
    current: np.ndarray  # armature current [A]
    saturation: np.ndarray  # uint8 codes of the active clips


class PlantData(NamedTuple):
    """What the robot really is: its chain, friction, drives and environment."""

    model: ChainData  # a system's: SystemData
    task: TaskData  # the contact force acts in the task's coordinates
    gear: np.ndarray  # (n,) gear ratios [-]
    viscous: np.ndarray  # (n,) motor-side viscous friction [N m s/rad]
    coulomb: np.ndarray  # (n, 2) motor-side Coulomb friction Tc+, Tc- [N m]
    friction: np.ndarray  # Friction.as_array()
    friction_acts: bool  # Friction.acts: False when every coefficient it scales is zero
    drives: np.ndarray  # Drives.as_array(): (4, n) Km, R, i_max, V_max
    limits_on: bool  # the drives clip current and voltage
    contact: np.ndarray  # PlaneContact.as_array()
    sensor: np.ndarray  # Sensor.as_array(): what the controller reads of the contact force


class LawData(NamedTuple):
    """What the control law of :func:`varigain.control.law.control_sample` reads.

    Flat on purpose: numba updates the reference count of every array in a bundle it binds,
    and the law is inlined into the loop's sample, so each array here costs per sample
    (measured: nesting the impedance filter's five arrays cost 5 % of the loop); the filter's
    four matrices are one stacked array for the same reason.
    """

    gain_kind: int  # gains.CONSTANT or gains.SATURATING
    shape: int  # gains.SHAPES code
    gains: Matrix  # (3, m) gain parameters (gains.gain_diagonals)
    impedance: Stack  # (4, m, m) the filter's A^-1, A, B, K (impedance.AINV ..)
    accel_bound: Vector  # (m,) a_b on |xdd_a| [m/s^2], or empty: no bound
    feedforward: bool  # add J^T f_m (eq. 4)
    task_kind: int  # the task's kind (POSITION, POSE), for its error
    force_target: Vector  # (m,) f_d of the impedance filter [N]
    # (4, n) the null-space posture (control.posture): rows k_p,n, k_max,n, v_0,n and q_n
    # [rad]; (4, 0) for an arm with as many joints as task rows, which has no null space
    posture: Matrix
    # the drives law (control.room, a_max = "drives"): k_max follows the drives' room
    follows_drives: bool
    room_axes: Matrix  # (room.AXIS_ROWS, m): the box's shape, k_max's cap and floor
    room_drives: Matrix  # (room.DRIVE_ROWS, n): the controller's drive data and gears
    utilisation: float  # the fraction of each drive's limits the law may use
    dwell: float  # samples k* must stay above rise * k_max before k_max rises
    rise: float  # 1 + delta of that rule
    rise_budget: float  # the total logarithmic rise of k_max allowed per axis [-]
    observer_gain: float  # 1 - exp(-L dt) of the disturbance observer (0: none)
    inv_dt: float  # 1 / the control period [1/s], for the observer's difference
    # its reference governor (room.advance_clock): sigma's rate [1/s] (0: none), floor [-],
    # and the room below which it slows [m/s^2]
    governor_rate: float
    governor_floor: float
    governor_margin: float


class ControlData(NamedTuple):
    """What the controller knows and does: its model, task, law and impedance filter."""

    model: ChainData  # the model the law inverts (a system's: SystemData)
    task: TaskData
    model_is_plant: bool  # its data equal the plant's: the loop evaluates the model once
    law: LawData
    phi: Matrix  # (2m, 2m) the impedance filter's discrete state transition
    gamma: Matrix  # (2m, m) its input matrix (impedance.Discretised)


class ReferenceData(NamedTuple):
    """The desired trajectory x_d(t) (:func:`varigain.trajectories.reference_at`)."""

    kind: int
    params: Vector


class StepState(NamedTuple):
    """The single step's own state and scratch, beside the law's (:attr:`LawWork.rule`).

    What :class:`varigain.sim.step.ControllerStep` keeps between calls.
    """

    impedance: Vector  # (2m,) the impedance filter's state (x_a, xd_a)
    law_before: Matrix  # (room.STATE_ROWS, m) the law's state before the sample, restored
    # when the torque comes out non-finite
    des: Matrix  # (3, m) the sample's reference x_o, xd_o, xdd_o
    fi: Vector  # (m,) the filter's input f_m - f_d [N]
    scratch: Vector  # (5m,) the filter update's scratch
    ws: Vector  # (kernels.STRIDE n,) the model kernel's workspace


class StepData(NamedTuple):
    """Everything the single step reads and writes: the loop's own bundles and its state.

    :mod:`varigain.sim.flat` lays it out in one buffer, so that a call passes three arrays
    (numba unboxes every array of a bundle on every call: measured 7.0 us per call for 40
    arrays in named tuples, against 0.6 us for three buffers).
    """

    control: ControlData
    reference: ReferenceData
    terms: ModelTerms
    work: LawWork
    state: StepState


class IntegratorData(NamedTuple):
    """Sampling, integration and the guards that stop a run."""

    dt: float  # control period [s]
    substeps: int  # Runge-Kutta 4 steps per period
    max_condition: float  # stop when cond_F(J) exceeds it
    max_joint_speed: float  # stop, as diverged, above it [rad/s]
    joint_limits: np.ndarray  # (n, 2) [rad]
    joint_limit_guard: bool  # stop when a joint leaves its limits


class LoopState(NamedTuple):
    """What a run carries from sample to sample, updated in place by the loop."""

    q: np.ndarray  # (n,) joint positions [rad]
    qd: np.ndarray  # (n,) joint velocities [rad/s]
    impedance: np.ndarray  # (2m,) the impedance filter's state (x_a, xd_a)
    sensor: np.ndarray  # the force sensor's filter and delay line (plant.sensor)
    rng: np.ndarray  # (1,) uint64: the state of the sensor noise's generator
    law: np.ndarray  # (room.STATE_ROWS, m): the drives law's k_max and its rule's state


class Records(NamedTuple):
    """The loop's outputs, one row per sample.

    Shapes: :func:`varigain.sim.simulate.record_shapes`.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    cart: np.ndarray
    des: np.ndarray
    force: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    voltage: np.ndarray
    current: np.ndarray
    saturation: np.ndarray
    lyapunov: np.ndarray


class Status(IntEnum):
    """Why the loop stopped; :attr:`message` words it (as diffrax's ``RESULTS``)."""

    OK = 0
    NON_FINITE = 1
    SINGULAR = 2
    JOINT_LIMIT = 3
    DIVERGED = 4  # a finite state whose joint speed passed the bound

    @property
    def message(self) -> str:
        """The stop reason in words ("" for OK)."""
        return _MESSAGES[self]


_MESSAGES = {
    Status.OK: "",
    Status.NON_FINITE: "the state diverged (it became non-finite)",
    Status.SINGULAR: "the task Jacobian became near-singular",
    Status.JOINT_LIMIT: "a joint left its limits",
    Status.DIVERGED: "the state diverged",
}
