"""Test FMU: a NeuroArm-3 plant with someone else's names and conventions.

Wraps robopid's ``RodriguesEngine`` (RK4, 1 ms substeps: our plant FMU's computation) on the
built-in NeuroArm-3 URDF, but speaks another vendor's interface:

* ``motor_torque[i]`` and ``load_torque[i]`` (N.m, added) in, ``joint_angle_deg[i]`` (deg) and ``joint_rate_deg_s[i]``
  (deg/s) out — no direct feedthrough;
* joint 2's axis is flipped: its angle, rate and torque are the negatives of ours;
* joint 3's encoder zero is 90 deg away from ours: ``joint_angle_deg[3] = deg(q3) + 90``;
* the initial state is ``initial_angle_deg[i]`` in this FMU's convention.

So the controller's q = gain·angle + offset with gain = π/180 (−π/180 for joint 2) and
offset = −π/2 for joint 3, and motor_torque = gain·tau with gain = −1 for joint 2.
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Variability, Real

from cosim_test_base import CosimTestSlave

SIGN = (1.0, -1.0, 1.0)
ZERO_DEG = (0.0, 0.0, 90.0)


class ForeignDegPlant(CosimTestSlave):
    UNITS = {**{f"joint_angle_deg[{i}]": "deg" for i in (1, 2, 3)},
             **{f"initial_angle_deg[{i}]": "deg" for i in (1, 2, 3)},
             **{f"joint_rate_deg_s[{i}]": "deg/s" for i in (1, 2, 3)},
             **{f"motor_torque[{i}]": "N.m" for i in (1, 2, 3)},
             **{f"load_torque[{i}]": "N.m" for i in (1, 2, 3)}}
    DEPENDENCIES = {**{f"joint_angle_deg[{i}]": [] for i in (1, 2, 3)},
                    **{f"joint_rate_deg_s[{i}]": [] for i in (1, 2, 3)}}

    description = "NeuroArm-3 in degrees, joint 2 axis flipped, joint 3 zero at 90 deg"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.torque = [0.0, 0.0, 0.0]
        self.load = [0.0, 0.0, 0.0]
        self.initial = [0.0, 0.0, 0.0]
        self.engine = None
        self.q = [0.0, 0.0, 0.0]
        self.qd = [0.0, 0.0, 0.0]
        for i in range(3):
            self.register_variable(Real(
                f"motor_torque[{i + 1}]", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                description=f"motor torque of joint {i + 1}", getter=lambda i=i: self.torque[i],
                setter=lambda v, i=i: self.torque.__setitem__(i, v)))
        for i in range(3):
            self.register_variable(Real(
                f"load_torque[{i + 1}]", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                description=f"load disturbance torque at joint {i + 1}", getter=lambda i=i: self.load[i],
                setter=lambda v, i=i: self.load.__setitem__(i, v)))
        for i in range(3):
            self.register_variable(Real(
                f"joint_angle_deg[{i + 1}]", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                description=f"angle of joint {i + 1}", getter=lambda i=i: self._angle(i)))
        for i in range(3):
            self.register_variable(Real(
                f"joint_rate_deg_s[{i + 1}]", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                description=f"rate of joint {i + 1}", getter=lambda i=i: SIGN[i] * math.degrees(self.qd[i])))
        for i in range(3):
            self.register_variable(Real(
                f"initial_angle_deg[{i + 1}]", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                description=f"initial angle of joint {i + 1}", getter=lambda i=i: self.initial[i],
                setter=lambda v, i=i: self._set_initial(i, v)))

    def _angle(self, i):
        return SIGN[i] * math.degrees(self.q[i]) + ZERO_DEG[i]

    def _set_initial(self, i, value):
        self.initial[i] = value
        self.q[i] = SIGN[i] * math.radians(value - ZERO_DEG[i])

    def exit_initialization_mode(self):
        import robopid
        from robopid.engines import RodriguesEngine

        self.engine = RodriguesEngine(robopid.builtin_urdf_path("neuroarm3"), integrator="rk4", max_substep_s=1e-3)
        self.engine.reset(self.q, [0.0, 0.0, 0.0])

    def do_step(self, current_time, step_size):
        tau = [SIGN[i] * (self.torque[i] + self.load[i]) for i in range(3)]
        self.engine.step(tau, step_size)
        self.q = self.engine.q.tolist()
        self.qd = self.engine.qd.tolist()
        return True
