"""The paper's controller, friction, drives and contact in NumPy: an independent reference.

Written from the equations (eqs. 4-10 of the paper and ``docs/modelling.md``), not from the
kernels, so that the tests can hold the compiled control law against it sample by sample,
and the benchmark (``bench/peers.py``) can wrap each peer library's model terms around it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from varigain.control import singular
from varigain.control.controller import posture_rows
from varigain.scenario import Experiment


class NumpyLoop:
    """Controller, friction, drives and contact in NumPy (the paper scenario's choices)."""

    def __init__(self, exp: Experiment, controller_index: int) -> None:
        self.exp = exp
        self.ctrl = exp.controllers[controller_index]
        robot = exp.plant.robot
        self.robot = robot
        self.dt = exp.settings.control_period
        disc = self.ctrl.impedance.discretise(self.dt)
        self.phi, self.gamma = disc.phi, disc.gamma
        self.ainv, self.B, self.K = disc.ainv, disc.damping, disc.stiffness
        self.task = exp.task
        self.m = exp.task.dimension
        self.state = np.zeros(2 * self.m)
        g = self.ctrl.gains
        self.kind, self.gp = g.kind, g.params
        fr = exp.plant.friction
        self.cs, self.vs, self.v0 = fr.coulomb_scale, fr.viscous_scale, fr.velocity_scale
        d = robot.drives
        assert d is not None
        self.km, self.res = d.torque_constant, d.resistance
        self.imax, self.vmax = d.current_limit, d.voltage_limit
        self.limits = exp.plant.drive_limits
        c = exp.plant.contact
        self.n_, self.h, self.km_env = c.normal, c.height, c.stiffness
        self.contact_on = c.enabled
        self.posture_rows = posture_rows(self.ctrl, robot, exp.q0)
        self.pose = self.task.dimension > self.task.position_rows

    def contact(self, x, xd):
        delta = self.n_ @ x - self.h
        if not self.contact_on or delta >= 0:
            return np.zeros(self.m)
        return self.km_env * delta * self.n_

    def friction(self, qd):
        r = self.robot
        sigma = np.tanh(qd / self.v0) * np.sign(r.gear)
        fc = r.coulomb[:, 0] * np.maximum(sigma, 0) - r.coulomb[:, 1] * np.minimum(sigma, 0)
        return r.gear * (self.vs * r.viscous * r.gear * qd + self.cs * fc)

    def gains(self, e, ed):
        if self.kind == 0:
            return self.gp[0], self.gp[1]
        kp, kmax, v0 = self.gp
        u = kp / kmax * e
        P = np.where(np.abs(u) < 1e-4, 1 - u * u / 3, np.tanh(u) / np.where(u == 0, 1, u))
        w = ed / v0
        Q = np.where(np.abs(w) < 1e-4, 1 - w * w / 3, np.tanh(w) / np.where(w == 0, 1, w))
        return kp * P, 2 * np.sqrt(kp * P) * Q

    def posture(self, q, qd):
        """qdd_n of the null-space posture, eqs. (7)-(10) per joint (control.posture)."""
        kp, kmax, v0, target = self.posture_rows
        e, ed = target - q, -qd
        u = kp / kmax * e
        P = np.where(np.abs(u) < 1e-4, 1 - u * u / 3, np.tanh(u) / np.where(u == 0, 1, u))
        w = ed / v0
        Q = np.where(np.abs(w) < 1e-4, 1 - w * w / 3, np.tanh(w) / np.where(w == 0, 1, w))
        return kp * P * e + 2 * np.sqrt(kp * P) * Q * ed

    @staticmethod
    def damping(Jinv):
        """Chiaverini's schedule on s = 1 / |J^-1|_F (docs/modelling.md, redundant arms)."""
        s = 1.0 / np.linalg.norm(Jinv)
        if s >= singular.ONSET:
            return 0.0
        return singular.MAX_DAMPING**2 * (1.0 - (s / singular.ONSET) ** 2)

    def control(self, t, M, c, g, x, J, jdqd, qd, f, q=None):
        m = self.m
        xa, xda = self.state[:m], self.state[m:]
        xdda = self.ainv @ (f - self.B @ xda - self.K @ xa)
        xd_, xdd_, xddd_ = self.exp.trajectory.at(t)
        xo, xdo, xddo = xd_ - xa, xdd_ - xda, xddd_ - xdda
        xdot = J @ qd
        e, ed = xo - x, xdo - xdot
        if self.pose:  # the orientation rows: R_o = exp(-x_a) exp(r_d), e = log(R_o R^T)
            k = m - 3
            Ro = pin.exp3(-xa[k:]) @ pin.exp3(xd_[k:])
            e[k:] = pin.log3(Ro @ pin.exp3(x[k:]).T)
        kp, kv = self.gains(e, ed)
        a = xddo + kv * ed + kp * e
        m = J.shape[0]
        if m == J.shape[1]:
            Jinv = np.linalg.inv(J)
            lam2 = self.damping(Jinv)
            if lam2 > 0:  # near a singularity: damped least squares
                Jinv = J.T @ np.linalg.inv(J @ J.T + lam2 * np.eye(m))
            y = Jinv @ (a - jdqd)
        else:  # a redundant arm: the dynamically consistent inverse, the posture projected
            Minv_Jt = np.linalg.solve(M, J.T)
            Jsharp = Minv_Jt @ np.linalg.inv(J @ Minv_Jt)
            null = np.eye(J.shape[1]) - Jsharp @ J
            lam2 = self.damping(Jsharp)
            if lam2 > 0:  # the task's inverse damped; the projection keeps the exact one
                mu = np.trace(J @ Minv_Jt) / np.sum(J * J)
                Jsharp = Minv_Jt @ np.linalg.inv(J @ Minv_Jt + lam2 * mu * np.eye(m))
            y = Jsharp @ (a - jdqd) + null @ self.posture(q, qd)
        tau = M @ y + c + g + J.T @ f
        self.state = self.phi @ self.state + self.gamma @ f
        return tau, e

    def drive(self, tau_cmd, qd):
        if not self.limits:
            return tau_cmd
        G = self.robot.gear
        emf = self.km * G * qd
        i_cmd = tau_cmd / (G * self.km)
        i1 = np.clip(i_cmd, -self.imax, self.imax)
        v = np.clip(self.res * i1 + emf, -self.vmax, self.vmax)
        i = np.clip((v - emf) / self.res, -self.imax, self.imax)
        return G * self.km * i

    def run_rk4(self, terms, plant_terms, accel, horizon):
        """Closed loop with RK4 plant stages, the scenario's substeps per period, the torque
        held over them; returns the task errors, (samples, m)."""
        q, qd = self.exp.q0.copy(), np.zeros(self.robot.dof)
        steps = int(round(horizon / self.dt))
        errors = np.zeros((steps + 1, self.m))
        substeps = self.exp.settings.plant_substeps
        h = self.dt / substeps

        def f(qs, vs, tau):
            p, J = plant_terms(qs)
            fe = self.contact(p, J @ vs)
            return accel(qs, vs, tau - self.friction(vs) - J.T @ fe)

        for k in range(steps + 1):
            M, c, g, x, J, jdqd = terms(q, qd)
            force = self.contact(x, J @ qd)
            tau_cmd, errors[k] = self.control(k * self.dt, M, c, g, x, J, jdqd, qd, force, q)
            if k == steps:
                break
            tau = self.drive(tau_cmd, qd)
            for j in range(substeps):
                a1 = (
                    accel(q, qd, tau - self.friction(qd) - J.T @ force)
                    if j == 0
                    else f(q, qd, tau)
                )
                v1 = qd
                v2 = qd + h / 2 * a1
                a2 = f(q + h / 2 * v1, v2, tau)
                v3 = qd + h / 2 * a2
                a3 = f(q + h / 2 * v2, v3, tau)
                v4 = qd + h * a3
                a4 = f(q + h * v3, v4, tau)
                q = q + h / 6 * (v1 + 2 * v2 + 2 * v3 + v4)
                qd = qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        return errors
