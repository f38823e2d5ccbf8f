"""Independent reference: a Pinocchio model built directly from a ChainModel's numbers.

The ChainModel convention (all frames parallel to the base at q = 0) maps onto Pinocchio with
identity joint rotations: joint i sits at O_i, expressed in joint i−1's frame as ρ_{i−1,i−1}
(or O_1 for the first joint); each body's inertia has its COM at O_i C_i and the tensor J_Ci.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def pinocchio_model(chain) -> pin.Model:
    model = pin.Model()
    model.gravity.linear = np.asarray(chain.gravity, dtype=float)
    parent = 0
    for i in range(chain.n):
        offset = chain.first_joint_origin if i == 0 else chain.joint_to_next[i - 1]
        placement = pin.SE3(np.eye(3), np.asarray(offset, dtype=float))
        if chain.joint_types[i] == "revolute":
            joint = pin.JointModelRevoluteUnaligned(np.asarray(chain.axis[i], dtype=float))
        else:
            joint = pin.JointModelPrismaticUnaligned(np.asarray(chain.axis[i], dtype=float))
        jid = model.addJoint(parent, joint, placement, chain.joint_names[i])
        inertia = pin.Inertia(float(chain.mass[i]), np.asarray(chain.joint_to_com[i]), np.asarray(chain.inertia_com[i]))
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        parent = jid
    tool = pin.SE3(np.eye(3), np.asarray(chain.joint_to_next[-1], dtype=float))
    model.addFrame(pin.Frame("tool", parent, 0, tool, pin.FrameType.OP_FRAME))
    return model


class PinocchioReference:
    """M(q), C(q, qd) qd, gravity (our sign), ABA and tool position from Pinocchio."""

    def __init__(self, chain):
        self.model = pinocchio_model(chain)
        self.data = self.model.createData()

    def inertia(self, q):
        M = pin.crba(self.model, self.data, np.asarray(q, float))
        return np.triu(M) + np.triu(M, 1).T

    def gravity(self, q):
        # Pinocchio: M qdd + C qd + g = tau;  ours: A qdd + C qd − Q^g = Q^m  ⇒  Q^g = −g
        return -pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float))

    def coriolis_force(self, q, qd):
        q = np.asarray(q, float)
        qd = np.asarray(qd, float)
        zero = np.zeros(self.model.nv)
        return pin.rnea(self.model, self.data, q, qd, zero) - pin.rnea(self.model, self.data, q, zero * 0, zero)

    def forward_dynamics(self, q, qd, tau):
        return pin.aba(self.model, self.data, np.asarray(q, float), np.asarray(qd, float), np.asarray(tau, float))

    def tool_position(self, q):
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        return self.data.oMf[self.model.getFrameId("tool")].translation.copy()
