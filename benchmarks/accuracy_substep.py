"""Accuracy of the plant's RK4 substep in the paper's closed loop (not a speed benchmark).

Largest difference in q between the closed loop with an RK4 plant (substep 1, 0.5, 0.4 ms)
and the same loop with a DOP853 plant at rtol 1e-12 (the table in docs/fmus.md):

    python benchmarks/accuracy_substep.py [neuroarm3,neuroarm6]
"""
import sys, numpy as np, robopid
from robopid.control.tuning import lambda_tuning
from robopid.control.computed_torque import ComputedTorqueController
from robopid.dynamics.integrators import integrate_fixed_step, integrate_adaptive
def closed(name, lam, f, T, td, sub, h=1e-3):
    r = robopid.load_robot(name); n=r.n
    plant = r.with_mass_factors(np.full(n, f))
    q = np.zeros(n); q[1]=np.pi/4; v=np.zeros(n)
    qr = np.zeros(n); qr[:3]=1
    ctl = ComputedTorqueController(r, lambda_tuning(lam)); ctl.reset(q, v, qr)
    N = int(round(T/h)); Q=np.empty((N+1,n)); Q[0]=q
    for k in range(N):
        tau, u = ctl.output(q, v, qr); ctl.advance(q, v, qr, h)
        tt = tau.copy(); tt[0] += 1.0 if k*h >= td else 0.0
        if sub is None: q, v, _ = integrate_adaptive(plant, q, v, tt, h, rtol=1e-12, atol=1e-13)
        else: q, v, _ = integrate_fixed_step(plant, q, v, tt, h, sub)
        Q[k+1]=q
    return Q
for name in (sys.argv[1] if len(sys.argv) > 1 else "neuroarm3,neuroarm6").split(","):
    for lam, T, td in [(0.5, 20, 10), (0.1, 5, 2)]:
        for f in (1.0, 1.3):
            ref = closed(name, lam, f, T, td, None)
            out = {s: f"{np.max(np.abs(closed(name, lam, f, T, td, s)-ref)):.1e}" for s in (1e-3, 5e-4, 4e-4)}
            print(name, lam, f, out, flush=True)
