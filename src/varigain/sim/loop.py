"""The compiled closed loop of Fig. 1: every sample of a run in one kernel, no Python between.

Per control sample k (t_k = k dt): the sensors read q, qd and the contact force; the control
law (:mod:`varigain.control.law`) computes the commanded torque; the drives turn it into the
torque they can deliver, which is held (zero-order hold) while the plant

    M(q) qdd + C(q, qd) qd + g(q) + theta(qd) + J^T f_m(x, xd) = tau_delivered     eq. (1)

is integrated to t_{k+1} by classical fixed-step Runge-Kutta 4 with ``plant_substeps`` steps.
The contact force inside the plant is evaluated at every Runge-Kutta stage; the sensor reads it
once per sample.

This module is also the template of the kernels compiled per robot (:mod:`varigain.sim.forms`):
its source followed by the robot's generated ``model_terms`` and ``plant_terms``
(:mod:`varigain.jit`), its ``inertia_solve``, ``task_inverse`` and ``dimensions``, and the
law compiled for its shape (``sample_law``), which then replace the generic ones below. So it
imports only absolute names and keeps every robot-dependent call behind those six. The
single-step controller's kernel lives here for the same reason.

Per sample the loop is one chain of dependent operations (state, model, solve, next stage),
so its cost is latency: work that does not depend on the chain is started early (the friction
before the stage's model) so that the CPU overlaps it, work that needs only t (the reference)
runs before the samples, and work that feeds nothing back (the Lyapunov function) after them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from varigain._numerics import ERROR_MODEL, FASTMATH
from varigain.bundles import (
    DriveOutput,
    LawWork,
    ModelTerms,
    StepData,
)
from varigain.control import law, room
from varigain.control.impedance import bounded_update, impedance_update
from varigain.dynamics import kernels
from varigain.plant.contact import plane_force
from varigain.plant.drives import drive_output
from varigain.plant.friction import friction_torque
from varigain.plant.sensor import read
from varigain.sim import flat
from varigain.sim.guards import OK, guard
from varigain.sim.law_kernels import law_kernel
from varigain.trajectories import reference_at

#: The single step's buffers seen as its bundle (:class:`varigain.bundles.StepData`), compiled
#: from the bundles' own fields (:mod:`varigain.sim.flat`).
unpack_step = flat.unpacker(StepData)


# -- hooks: the forms compiled for a shape or a robot (varigain.sim.forms) redefine these, and
# -- only these, after this module's source; everything else is the same code in every form
@njit(cache=True, inline="always")
def model_terms(chain, task, q, qd, ws, out):
    """The model terms of :func:`kernels.chain_terms` at (q, qd), from the chain's data arrays."""
    kernels.chain_terms(chain, task, q, qd, ws, out)


@njit(cache=True, inline="always")
def plant_terms(chain, task, q, qd, ws, out):
    """The terms the plant needs (all but Jdot qd); the generated version skips Jdot qd."""
    model_terms(chain, task, q, qd, ws, out)


@njit(cache=True, inline="always")
def inertia_solve(M, b, L, x):
    """Qdd from M qdd = b (:func:`kernels.spd_solve`).

    The loop compiled for a robot or a shape replaces it with the same solve traced for its n
    (:func:`varigain.jit.emit.solver_source`).
    """
    return kernels.spd_solve(M, b, L, x)


@njit(cache=True, inline="always")
def task_inverse(terms, work):
    """J's inverse for the law (:func:`law.task_inverse`).

    The loop compiled for a robot with more joints than task rows replaces it with the same
    elimination traced for its n and m (:func:`varigain.jit.emit.inverse_source`).
    """
    law.task_inverse(terms, work)


@njit(cache=True, inline="always")
def dimensions(q0, task):
    """(n, m): the joints and the task rows of a run.

    The loop compiled per robot replaces this with the robot's constants, so that every loop
    over joints or task rows has a fixed trip count and is unrolled.
    """
    return q0.shape[0], task.rows.shape[0]


#: The law, for any shape; the forms for a shape call it compiled for theirs.
sample_law = law_kernel()


@njit(cache=True, inline="always")
def step_bundles(floats, ints, table):
    """The single step's bundles viewed in its buffers (:func:`controller_step`).

    A system's form (:mod:`varigain.systems`) views its parameters
    (:class:`varigain.bundles.SystemData`) in the place of a chain's data.
    """
    return unpack_step(floats, ints, table)


@njit(cache=True, inline="always")
def to_inputs(terms, tau):  # noqa: ARG001 -- a system's form maps tau through G(q)
    """The law's ``tau`` as the inputs it commands, in place: an arm's joint torques as they are.

    A system with an actuation map makes them its inputs u = G(q)^-1 tau, with the G(q) its
    model's terms hold at the sample (and overwrite: they are filled again at the next). The
    loop (:func:`deliver`) and the single step (:func:`controller_step`) both call it.
    """


@njit(cache=True, inline="always")
def actuation_size(n):  # noqa: ARG001 -- a system's form returns n
    """The size of the actuation map G(q) in the model's terms: 0, none for an arm.

    An arm's drives deliver the joint torques; a system with an actuation map
    (:mod:`varigain.systems`) fills its G(q) with its terms, for the drives law's room.
    """
    return 0


@njit(cache=True, inline="always")
def deliver(control, plant, tcmd, q, qd, terms, drive):
    """The drives' output for the law's command ``tcmd`` at the sample (q, qd), into ``drive``.

    A serial arm's law commands joint torques and its DC drives deliver them
    (:func:`varigain.plant.drives.drive_output`). A system's form (:mod:`varigain.systems`)
    replaces this hook: it rewrites ``tcmd`` as the inputs commanded (:func:`to_inputs`, with
    the model's ``terms`` at the sample), which the loop records, and clips them.
    """
    drive_output(plant.drives, plant.gear, plant.limits_on, tcmd, qd, drive)


@njit(cache=True, inline="always")
def stage_force(plant, q, u, gq, out):
    """The generalised force the held inputs ``u`` exert at a stage's q: ``u`` itself here.

    An arm's drives deliver joint torques; a system's form (:mod:`varigain.systems`) returns
    G(q) u in ``out``, with ``gq`` (n, n) its scratch.
    """
    return u


# -- end of the hooks


@njit(cache=True, inline="always")
def _accel_from_terms(tau, fric, terms, fenv, rhs, L, qdd, touching):
    """Qdd of eq. (1) from the model terms, the friction and the contact force at one state.

    ``touching`` False: there is no environment, and J^T f_m (zero) is not formed.

    M is positive definite at every finite state; when the solve fails (a non-finite state or
    torque reached it) qdd is NaN, so that the state becomes non-finite and the next sample's
    guard reports it there, with the state that carries it.
    """
    M, c, g, J = terms.M, terms.c, terms.g, terms.J
    n = tau.shape[0]
    m = J.shape[0]
    for i in range(n):
        v = tau[i] - c[i] - g[i] - fric[i]
        if touching:
            for r in range(m):
                v -= J[r, i] * fenv[r]
        rhs[i] = v
    if not inertia_solve(M, rhs, L, qdd):
        for i in range(n):
            qdd[i] = np.nan


@njit(cache=True, inline="always")
def _task_velocity(J, qd, out):
    for r in range(J.shape[0]):
        v = 0.0
        for j in range(qd.shape[0]):
            v += J[r, j] * qd[j]
        out[r] = v


@njit(cache=True, inline="always")
def _contact(env, p, J, qd, xdot, force):
    """The environment's force at the tool (position p, velocity J qd, into xdot)."""
    _task_velocity(J, qd, xdot)
    plane_force(env, p, xdot, force)


@njit(cache=True, inline="always")
def governed_reference(state, kind, params, m, t, dt, ref):
    """The reference on the governor's clock tau = t - lag (:func:`room.advance_clock`).

    x_d(tau), sigma x_d'(tau) and sigma^2 x_d''(tau) + sigma' x_d'(tau) into ``ref``, with
    sigma' from the last two rates. While the clock has lost nothing and runs at rate 1, ``ref``
    (the reference at t) is left as it is, bit for bit.
    """
    lag, sigma, before = state[room.LAG, 0], state[room.RATE, 0], state[room.RATE_PREV, 0]
    if lag == 0.0 and sigma == 1.0 and before == 1.0:
        return
    reference_at(kind, params, ref.shape[1], t - lag, ref[0], ref[1], ref[2])
    dsigma = (sigma - before) / dt
    for r in range(m):
        ref[2, r] = sigma * sigma * ref[2, r] + dsigma * ref[1, r]
        ref[1, r] = sigma * ref[1, r]


@njit(cache=True, inline="always")
def _copy_matrix(src, dst):
    """``dst[:, :] = src``, element by element, for two matrices of one shape.

    A slice assignment compiles numba's shape-mismatch message with it (its string
    formatting: 2.6 of the paper's single step's 9.1 s of compiling, measured with the law
    loaded from numba's cache); here the shapes are equal by construction.
    """
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


def run_loop(plant, control, reference, integrator, state, window, records):
    """Run the samples of a window, then the Lyapunov function; returns (status, recorded).

    The arguments are the bundles of :mod:`varigain.bundles`. ``state`` (q, qd, the filter's
    state) is the state at the window's first sample and is left at the sample after its last,
    so that consecutive windows continue one run. ``window`` is (k0, last): the global index
    of the window's first sample and of the run's last; the window has as many samples as
    ``records`` has rows.

    Python, calling the two compiled kernels: a compiled wrapper made numba link and optimise
    the samples' code once more, 3 s of every loop form's compile (measured on the paper's
    PUMA), for one call a window. Both kernels release the GIL.
    """
    status, count = _samples(plant, control, reference, integrator, state, window, records)
    law_data = control.law
    law.lyapunov_records(law_data.gain_kind, law_data.shape, law_data.gains,
                         law_data.follows_drives, records.cart, records.lyapunov,
                         count)  # fmt: skip
    return status, count


def compiled_forms():
    """How many forms this loop module (the template or a generated one) has compiled."""
    return len(_samples.signatures)


@njit(cache=True, nogil=True, fastmath=FASTMATH, error_model=ERROR_MODEL)
def _samples(plant, control, reference, integrator, loop_state, window, records):
    """Every sample of a window; returns (status, number of samples recorded)."""
    chain, pchain, task = control.model, plant.model, control.task
    gear, viscous, coulomb = plant.gear, plant.viscous, plant.coulomb
    fparams, env = plant.friction, plant.contact
    friction_acts = plant.friction_acts
    law_data, phi, gamma = control.law, control.phi, control.gamma
    shared = control.model_is_plant
    traj_kind, traj_params = reference.kind, reference.params
    dt, nsub, max_cond, max_speed, qlim, limit_guard = integrator
    (t_out, q_out, qd_out, cart_out, des_out, f_out, taucmd_out, tau_out, volt_out, amp_out,
     sat_out, _) = records  # fmt: skip
    q, qd, state, sensor_state, rng, law_state = loop_state  # carried across windows
    k0, last = window
    n, m = dimensions(q, task)
    steps = t_out.shape[0] - 1  # the window's last row
    ws = kernels.workspace(n)
    na = actuation_size(n)
    terms = ModelTerms(np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(m),
                       np.zeros((m, n)), np.zeros(m), np.eye(3), np.zeros((na, na)))  # fmt: skip
    # the plant's terms: the controller's arrays themselves when its model is the plant's, so
    # that the sampled terms serve the first Runge-Kutta stage too
    if shared:
        pterms = terms
    else:
        pterms = ModelTerms(np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(m),
                            np.zeros((m, n)), np.zeros(m), np.eye(3),
                            np.zeros((0, 0)))  # fmt: skip
    pp, pJ = pterms.p, pterms.J
    work = LawWork(n, m, np.zeros((n, 2 * n)), np.zeros((law.SCRATCH_SLOTS, n, n)),
                   np.zeros((n, m)), np.zeros(n), np.zeros((law.CART_ROWS, m)),
                   np.zeros(n), law_state)  # fmt: skip
    cart, tcmd = work.cart, work.tau
    imp_maps, imp_bound = law_data.impedance, law_data.accel_bound
    bounded = imp_bound.shape[0] > 0
    drive = DriveOutput(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.uint8))
    tau, volt, amp, sat = drive  # sat: the drives' saturation codes
    xdot, fenv, fric, rhs, L = np.zeros(m), np.zeros(m), np.zeros(n), np.zeros(n), np.zeros((n, n))
    f, fs = np.zeros(m), np.zeros(m)  # the true contact force, and what the sensor reads of it
    sensor = plant.sensor
    fd, fi = law_data.force_target, np.zeros(m)  # f_d, and the impedance's input f_s - f_d
    scratch = np.zeros(5 * m)
    kq, kv = np.zeros((4, n)), np.zeros((4, n))  # RK4 stage velocities and accelerations
    qs, vs = np.zeros(n), np.zeros(n)
    xr, xdr, xddr = np.zeros(m), np.zeros(m), np.zeros(m)  # the reference at t
    ref = np.zeros((3, m))  # the reference at the sample, as the law reads it
    acc = np.zeros(n)  # a stage's accelerations
    gq, gu = np.zeros((n, n)), np.zeros(n)  # a system's actuation map and force (stage_force)
    h = dt / nsub
    # free motion (the environment disabled): no contact force at any stage, so the stages skip
    # the tool's velocity and the plane (measured on the panda scenario: 4 % of the loop)
    touching = env[0] != 0.0
    governed = law_data.governor_rate > 0.0
    # the reference needs only t: computed for all samples first, where its libm calls do not
    # compete with the loop's chain (measured: 6 % faster than overlapping it per sample). Its
    # size is an array's, a number at run time and not the form's constant m: one compiled
    # reference_at serves every form and the scenario's own sampling (4 s of each form's
    # compile)
    for k in range(steps + 1):
        reference_at(traj_kind, traj_params, xr.shape[0], (k0 + k) * dt, xr, xdr, xddr)
        for r in range(m):
            des_out[k, 0, r] = xr[r]
            des_out[k, 1, r] = xdr[r]
            des_out[k, 2, r] = xddr[r]
    for k in range(steps + 1):
        t = (k0 + k) * dt
        for row in range(3):
            for r in range(m):
                ref[row, r] = des_out[k, row, r]
        if governed:  # the drives law's reference governor: the record is what the law used
            governed_reference(law_state, traj_kind, traj_params, m, t, dt, ref)
            for row in range(3):
                for r in range(m):
                    des_out[k, row, r] = ref[row, r]
        # sensors: joint state and the force of the environment at the tool (where the
        # plant's kinematics put it); the controller's model at the measured state
        model_terms(chain, task, q, qd, ws, terms)
        if not shared:
            plant_terms(pchain, task, q, qd, ws, pterms)
        _contact(env, pp, pJ, qd, xdot, f)
        read(sensor, sensor_state, rng, f, fs)
        task_inverse(terms, work)
        cond = sample_law(law_data, state, q, qd, fs, ref, terms, work)
        deliver(control, plant, tcmd, q, qd, terms, drive)
        # records, element by element: the kernels work on arrays of their own, because a view
        # of a record's row costs two atomic reference-count updates each time it is made
        # (measured: 10 % of the loop)
        t_out[k] = t
        for i in range(n):
            q_out[k, i] = q[i]
            qd_out[k, i] = qd[i]
            tau_out[k, i] = tau[i]
            taucmd_out[k, i] = tcmd[i]
            volt_out[k, i] = volt[i]
            amp_out[k, i] = amp[i]
            sat_out[k, i] = sat[i]
        for r in range(m):
            f_out[k, r] = f[r]
            for row in range(law.CART_ROWS):
                cart_out[k, row, r] = cart[row, r]
        # guards on the sample just recorded, so the offending state is the last one kept
        stop = guard(q, qd, cond, max_speed, limit_guard, qlim, max_cond)
        if stop != OK:
            return stop, k + 1
        if k0 + k == last:
            break
        for r in range(m):
            fi[r] = fs[r] - fd[r]
        if bounded:
            bounded_update(phi, gamma, imp_maps, imp_bound, state, fi, scratch)
        else:
            impedance_update(phi, gamma, state, fi, scratch, m)
        for sub in range(nsub):
            # classical RK4; stage s starts from q + a_s h kq[s-1], qd + a_s h kv[s-1]. One
            # call site per kernel: they are inlined, and each copy costs compile time.
            for st in range(4):
                a = 0.0 if st == 0 else (0.5 * h if st < 3 else h)
                for i in range(n):
                    qs[i] = q[i] + a * kq[st - 1, i] if st > 0 else q[i]
                    vs[i] = qd[i] + a * kv[st - 1, i] if st > 0 else qd[i]
                    kq[st, i] = vs[i]
                # friction first: it needs only vs, so the CPU overlaps it with the model
                if friction_acts:  # else fric stays zero
                    friction_torque(gear, viscous, coulomb, fparams, vs, fric)
                if sub > 0 or st > 0:
                    plant_terms(pchain, task, qs, vs, ws, pterms)
                    if touching:  # else fenv stays zero, as f is
                        _contact(env, pp, pJ, vs, xdot, fenv)
                else:  # the first stage is at the sampled state: reuse the sensor's terms
                    for r in range(m):
                        fenv[r] = f[r]
                force = stage_force(plant, qs, tau, gq, gu)
                _accel_from_terms(force, fric, pterms, fenv, rhs, L, acc, touching)
                for i in range(n):
                    kv[st, i] = acc[i]
            for i in range(n):
                q[i] += h / 6.0 * (kq[0, i] + 2.0 * kq[1, i] + 2.0 * kq[2, i] + kq[3, i])
                qd[i] += h / 6.0 * (kv[0, i] + 2.0 * kv[1, i] + 2.0 * kv[2, i] + kv[3, i])
    return OK, steps + 1


#: What :func:`controller_step` returns, instead of cond_F(J) >= 0, for inputs it refused
#: before touching any state, and for a torque that came out non-finite (the impedance's
#: state then left as it was).
BAD_SHAPE, NOT_FINITE, TORQUE_NOT_FINITE = -1.0, -2.0, -3.0


@njit(cache=True, fastmath=FASTMATH, error_model=ERROR_MODEL)
def controller_step(floats, ints, table, t, q, qd, f):
    """One sample of the controller for :class:`.step.ControllerStep`; returns cond_F(J).

    The buffers hold a :class:`varigain.bundles.StepData` (:func:`varigain.sim.flat.flatten`):
    the loop's own controller and reference bundles, the model's terms, the law's work and
    the step's state. Here, not in the step's module, so that it is compiled with the robot's
    model. Inputs of the wrong length (BAD_SHAPE) or not finite (NOT_FINITE) return at once,
    before any state changes; a torque that is not finite (a singular model, an overflow)
    returns TORQUE_NOT_FINITE before the impedance's update.
    """
    control, reference, terms, work, state = step_bundles(floats, ints, table)
    n, m = work.n, work.m
    if q.shape[0] != n or qd.shape[0] != n or f.shape[0] != m:
        return BAD_SHAPE
    ok = np.isfinite(t)
    for i in range(n):
        ok = ok and np.isfinite(q[i]) and np.isfinite(qd[i])
    for r in range(m):
        ok = ok and np.isfinite(f[r])
    if not ok:
        return NOT_FINITE
    law_data, des = control.law, state.des
    reference_at(reference.kind, reference.params, des.shape[1], t, des[0], des[1], des[2])
    if law_data.governor_rate > 0.0:  # the drives law's reference governor
        governed_reference(work.rule, reference.kind, reference.params, m, t,
                           1.0 / law_data.inv_dt, des)  # fmt: skip
    model_terms(control.model, control.task, q, qd, state.ws, terms)
    task_inverse(terms, work)
    follows, before = law_data.follows_drives, state.law_before
    if follows:  # only the drives law changes its state
        _copy_matrix(work.rule, before)
    cond = sample_law(law_data, state.impedance, q, qd, f, des, terms, work)
    tau = work.tau
    to_inputs(terms, tau)
    for i in range(n):
        if not np.isfinite(tau[i]):
            if follows:
                _copy_matrix(before, work.rule)
            return TORQUE_NOT_FINITE
    fi = state.fi
    for r in range(m):
        fi[r] = f[r] - law_data.force_target[r]
    if law_data.accel_bound.shape[0] > 0:
        bounded_update(control.phi, control.gamma, law_data.impedance, law_data.accel_bound,
                       state.impedance, fi, state.scratch)  # fmt: skip
    else:
        impedance_update(control.phi, control.gamma, state.impedance, fi, state.scratch, m)
    return cond
