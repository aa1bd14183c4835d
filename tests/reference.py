"""Trusted references for the tests: Pinocchio models built from the same chain data."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from varigain.robots import SerialChain

#: A test arm of two revolute and two prismatic joints (its data are made up, see the file).
SLIDER3 = Path(__file__).parent / "data" / "slider3.urdf"


def rk4_step(accel, q, qd, tau, h):
    """One classical Runge-Kutta step of qdd = accel(q, qd, tau) over h [s], tau held."""
    a1 = accel(q, qd, tau)
    v2 = qd + h / 2 * a1
    a2 = accel(q + h / 2 * qd, v2, tau)
    v3 = qd + h / 2 * a2
    a3 = accel(q + h / 2 * v2, v3, tau)
    v4 = qd + h * a3
    a4 = accel(q + h * v3, v4, tau)
    return q + h / 6 * (qd + 2 * v2 + 2 * v3 + v4), qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)


def slider3() -> SerialChain:
    """The chain of :data:`SLIDER3` from its base to its tool link."""
    from varigain.robots.urdf import load_urdf

    return load_urdf(SLIDER3, "tool")


@dataclass
class PinArm:
    """A Pinocchio model of a :class:`SerialChain` and the frame id of its end effector."""

    chain: SerialChain
    model: pin.Model
    data: pin.Data
    tool: int

    def inertia(self, q):
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    def gravity(self, q):
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def coriolis(self, q, qd):
        return pin.nonLinearEffects(self.model, self.data, q, qd) - self.gravity(q)

    def coriolis_matrix(self, q, qd):
        return pin.computeCoriolisMatrix(self.model, self.data, q, qd).copy()

    def _rows(self):
        return list(self.chain.workspace_axes)

    def position(self, q):
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.tool].translation[self._rows()].copy()

    def jacobian(self, q):
        J = pin.computeFrameJacobian(
            self.model, self.data, q, self.tool, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return J[:3][self._rows()].copy()

    def jacobian_dot_qd(self, q, qd):
        pin.forwardKinematics(self.model, self.data, q, qd, np.zeros_like(q))
        pin.updateFramePlacements(self.model, self.data)
        acc = pin.getFrameClassicalAcceleration(
            self.model, self.data, self.tool, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return acc.linear[self._rows()].copy()

    def forward_dynamics(self, q, qd, tau):
        return pin.aba(self.model, self.data, q, qd, tau).copy()


def pinocchio_arm(chain: SerialChain) -> PinArm:
    """Pinocchio model of ``chain``: revolute-z (or prismatic-z) joints at its joint placements.

    The translation of the chain's data is varigain's own (the TSID peer controls this model
    too); the dynamics computed on it are Pinocchio's.
    """
    from varigain.peers.pinocchio_model import pinocchio_model

    model, fid = pinocchio_model(chain)
    return PinArm(chain, model, model.createData(), fid)


def urdf_arm(chain: SerialChain, path: str, tip: str) -> PinArm:
    """Pinocchio's own model of a URDF robot: parsed by Pinocchio, the joints off ``chain``
    held at their neutral value (as varigain holds them), the tool at the origin of ``tip``."""
    full = pin.buildModelFromUrdf(str(path))
    lock = [k for k in range(1, full.njoints) if full.names[k] not in chain.joint_names]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    return PinArm(chain, model, model.createData(), model.getFrameId(tip))
