"""FMU instances kept across runs (`robopid.cosim.fmu.InstanceCache`, ``simulate(instances=...)``).

The reference is the master's ordinary path: every run with new instances (instantiate, free).
Runs through one cache (fmi2Reset instead of free + instantiate) must give the same bytes, for
our plant and controller FMUs (pythonfmu with the status shim) and for plain pythonfmu FMUs
without the shim (tests/fmus_src), also after a run that failed mid-way (fmi2Error, fmi2Discard)
or at initialization (fmi2Fatal).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from robopid.cosim import (
    Component,
    Connection,
    Constant,
    CosimError,
    CouplingScheme,
    Experiment,
    Step,
    System,
    simulate,
)
from robopid.cosim.fmu import FmuInstance, InstanceCache, load_fmu

pytestmark = pytest.mark.fmu

GS = CouplingScheme.GAUSS_SEIDEL


def arm_system(fmus, mass_factor=1.0, lam=0.1, disturbance=1.0):
    """NeuroArm3 plant + controller, q_ref = 1 rad, a load step on joint 1 at t = 0.05 s."""
    n = 3
    plant = Component("plant", fmus["plant"], parameters={
        **{f"q0[{i}]": v for i, v in enumerate((0.0, math.pi / 4, 0.0), 1)},
        **{f"mass_factor[{i}]": mass_factor for i in range(1, n + 1)}})
    controller = Component("controller", fmus["controller"], parameters={"lambda": lam})
    connections = [Connection.between(f"plant.{v}[{i}]", f"controller.{v}[{i}]") for v in ("q", "qd")
                   for i in range(1, n + 1)]
    connections += [Connection.between(f"controller.tau[{i}]", f"plant.tau[{i}]") for i in range(1, n + 1)]
    stimuli = {**{f"controller.q_ref[{i}]": Constant(1.0) for i in range(1, n + 1)},
               "plant.tau_dist[1]": Step(0.05, 0.0, disturbance)}
    return System([plant, controller], connections, stimuli)


ARM_EXPERIMENT = Experiment(0.0, 0.1, 1e-3, GS)
#: (mass_factor, lambda, disturbance) per run; the third run fails at t = 0.05 s (the plant
#: refuses tau_dist = 1e308 with fmi2Error), the runs after it must not notice.
ARM_RUNS = [(1.0, 0.1, 1.0), (1.3, 0.2, 1.0), (1.1, 0.1, 1e308), (1.3, 0.2, 1.0), (0.8, 0.05, -2.0)]


def run_or_error(system, experiment, **kwargs):
    """The Results, or ("failed", component, function, time, partial values) of a CosimError."""
    try:
        return simulate(system, experiment, **kwargs)
    except CosimError as exc:
        return ("failed", exc.component, exc.function, exc.time_s, exc.partial_results.values.tobytes())


def assert_same(a, b):
    if isinstance(a, tuple):
        assert a == b
    else:
        assert a.names == b.names
        assert a.time.tobytes() == b.time.tobytes() and a.values.tobytes() == b.values.tobytes()


def test_our_fmus_give_the_same_bytes_with_kept_instances(neuroarm3_fmus):
    fresh = [run_or_error(arm_system(neuroarm3_fmus, *run), ARM_EXPERIMENT) for run in ARM_RUNS]
    assert fresh[2][:4] == ("failed", "plant", "fmi2SetReal", pytest.approx(0.05))
    assert not np.array_equal(fresh[0].values, fresh[1].values)  # the parameters do matter
    with InstanceCache() as cache:
        for _ in range(2):  # the first run of the second pass follows the last one of the first
            for run, expected in zip(ARM_RUNS, fresh):
                assert_same(run_or_error(arm_system(neuroarm3_fmus, *run), ARM_EXPERIMENT, instances=cache), expected)
        # the plant that returned fmi2Error was freed and instantiated again, every other run reset
        assert cache.instantiated == 2 + 2  # first run, and the plant after each failed run
        assert cache.reused == 2 * len(ARM_RUNS) * 2 - cache.instantiated
        assert len(cache) == 2
    assert len(cache) == 0


def test_reset_brings_our_slaves_back_to_their_start_values(neuroarm3_fmus):
    """fmi2Reset (pythonfmu makes a new slave object) forgets parameters and state: the values
    read after a run and a reset equal those of a new instance."""
    for which, names in (("plant", ["mass_factor[2]", "q[2]", "qd[1]", "q0[2]"]),
                         ("controller", ["lambda", "kp", "ki", "tau[1]"])):
        description = load_fmu(neuroarm3_fmus[which])
        refs = [description.variables[n].value_reference for n in names]
        new = FmuInstance(description, which)
        try:
            start = new.slave.getReal(refs)
        finally:
            new.close()
        with InstanceCache() as cache:
            simulate(arm_system(neuroarm3_fmus, 1.3, 0.3), ARM_EXPERIMENT, instances=cache)
            kept = cache.acquire(description, which)  # reset
            try:
                after = kept.slave.getReal(refs)
            finally:
                cache.release([kept])
        assert after == start, (which, names)


@pytest.fixture(scope="module")
def plain_fmus(test_fmu_dir):
    return test_fmu_dir / "CosimIntegrator.fmu", test_fmu_dir / "CosimGain.fmu"


def integrator_loop(fmus, a, x0, fail_time=1e300):
    integrator, gain = fmus
    return System([Component("integ", integrator, parameters={"x0": x0, "fail_time": fail_time}),
                   Component("gain", gain, parameters={"k": -a})],
                  [Connection.between("integ.x", "gain.u"), Connection.between("gain.y", "integ.u")])


def test_plain_pythonfmu_fmus_give_the_same_bytes_with_kept_instances(plain_fmus):
    """FMUs built by plain pythonfmu (no status shim): a step that fails (fmi2Discard) and an
    initialization that raises (fmi2Fatal: the instance is abandoned) between good runs."""
    experiment = Experiment(0.0, 1.0, 0.1, GS)
    runs = [(1.0, 1.0), (2.0, 0.5), (1.0, 3.0, 0.25), (0.5, -1.0), (1.0, float("nan")), (3.0, 2.0), (2.0, 0.5)]
    fresh = [run_or_error(integrator_loop(plain_fmus, *run), experiment) for run in runs]
    assert fresh[2][:3] == ("failed", "integ", "fmi2DoStep")
    assert fresh[4][:3] == ("failed", "integ", "fmi2ExitInitializationMode")
    np.testing.assert_allclose(fresh[0]["integ.x"], 0.9 ** np.arange(11), rtol=1e-13)  # x_k = (1 - a h)^k x0
    with InstanceCache() as cache:
        for run, expected in zip(runs, fresh):
            assert_same(run_or_error(integrator_loop(plain_fmus, *run), experiment, instances=cache), expected)
        # new instances: the first run's two, then the integrator after its fmi2Fatal (abandoned);
        # after fmi2Discard the integrator is terminated and reset like after a good run
        assert cache.instantiated == 3
        assert len(cache) == 2


def test_a_rebuilt_fmu_or_other_logging_gets_a_new_instance(plain_fmus):
    integrator, _ = plain_fmus
    description = load_fmu(integrator)
    with InstanceCache() as cache:
        first = cache.acquire(description, "integ")
        cache.release([first])
        assert cache.acquire(description, "integ") is first  # reset and handed out again
        second = cache.acquire(description, "integ")
        assert second is not first  # the first is in use: a second instance
        cache.release([first, second])  # one is kept per name and file, the other freed
        assert len(cache) == 1
        other = cache.acquire(description, "integ", logging_on=False)
        assert other is not first and cache.instantiated == 3
        cache.release([other])
