"""Trusted references for the tests: Pinocchio models built from the same chain data."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from varigain.models import SerialChain


def _fixed(row: np.ndarray) -> pin.SE3:
    """The part of DH row (theta_off, d, a, alpha) after the joint rotation Rz(q)."""
    th, d, a, al = row
    rz = pin.SE3(pin.utils.rotate("z", th), np.zeros(3))
    tz = pin.SE3(np.eye(3), np.array([0.0, 0.0, d]))
    tx = pin.SE3(np.eye(3), np.array([a, 0.0, 0.0]))
    rx = pin.SE3(pin.utils.rotate("x", al), np.zeros(3))
    return rz * tz * tx * rx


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
        return list(self.chain.task_axes)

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
    """Pinocchio model of ``chain``: revolute-z joints placed by the DH rows."""
    model = pin.Model()
    parent = 0
    placement = pin.SE3.Identity()
    for i in range(chain.dof):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        X = _fixed(chain.dh[i])
        com = X.rotation @ chain.com[i] + X.translation
        tensor = X.rotation @ chain.link_inertia[i] @ X.rotation.T
        model.appendBodyToJoint(jid, pin.Inertia(chain.mass[i], com, tensor), pin.SE3.Identity())
        parent, placement = jid, X
    tool = placement * pin.SE3(np.eye(3), chain.tool)
    fid = model.addFrame(pin.Frame("tool", parent, tool, pin.FrameType.OP_FRAME))
    model.gravity.linear = chain.gravity_vector
    model.armature = chain.armature.copy()
    return PinArm(chain, model, model.createData(), fid)
