"""A Pinocchio model built from a varigain chain's own data, for the peers that need one.

Revolute-z (or prismatic-z) joints at the chain's joint placements, each link's mass, centre of
mass and inertia in its body frame, the armature, gravity, and the tool point as an operational
frame called "tool": the same rigid-body data varigain's kernels read, so that a peer and
varigain's laws control the same model (the tests hold Pinocchio's terms on it to the kernels').
"""

from __future__ import annotations

from typing import Any

import numpy as np

from varigain.robots import SerialChain
from varigain.robots.urdf import need_pinocchio


def pinocchio_model(chain: SerialChain) -> tuple[Any, int]:
    """(pin.Model, the tool frame's id) of ``chain``."""
    pin = need_pinocchio()
    _, mass, com, inertia, _, _, tool = chain.kernel_args()  # link data in the body frames
    model = pin.Model()
    parent = 0
    for i in range(chain.dof):
        place = chain.joints[i]
        kind = pin.JointModelPZ() if chain.prismatic[i] else pin.JointModelRZ()
        jid = model.addJoint(parent, kind, pin.SE3(place[:, :3], place[:, 3]), f"joint{i + 1}")
        model.appendBodyToJoint(jid, pin.Inertia(mass[i], com[i], inertia[i]), pin.SE3.Identity())
        parent = jid
    fid = model.addFrame(pin.Frame("tool", parent, pin.SE3(np.eye(3), tool),
                                   pin.FrameType.OP_FRAME))  # fmt: skip
    model.gravity.linear = chain.gravity_vector
    model.armature = chain.armature.copy()
    return model, int(fid)
