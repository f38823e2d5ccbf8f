"""Errors of the co-simulation master: each names the FMU file, component, variable or connection."""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

from robopid.errors import RobopidError

if TYPE_CHECKING:  # pragma: no cover
    from robopid.cosim.recorders import Results


class CosimConfigError(RobopidError, ValueError):
    """A system or experiment the master refuses before any FMU is stepped."""


class FmuFileError(CosimConfigError):
    """An FMU file that cannot be used: missing, corrupt, wrong FMI version/kind, no binary."""


class SystemCheckError(CosimConfigError):
    """One or more problems in connections, stimuli, parameters or recorded names.

    ``problems`` lists them all, each naming the entry at fault.
    """

    def __init__(self, problems: Sequence[str]):
        self.problems = list(problems)
        lines = "\n  ".join(self.problems)
        super().__init__(f"{len(self.problems)} problem(s) in the system:\n  {lines}")

    def __reduce__(self):  # picklable (variants may run in child processes)
        return (type(self), (self.problems,))


class AlgebraicLoopError(CosimConfigError):
    """A cycle of direct-feedthrough outputs: ``cycle`` lists ``component.variable`` in order."""

    def __init__(self, cycle: Sequence[str]):
        self.cycle = list(cycle)
        path = " -> ".join(self.cycle + self.cycle[:1])
        super().__init__(
            f"algebraic loop among direct-feedthrough outputs: {path} "
            "(Gauss-Seidel cannot order it; break it with a non-feedthrough component or use JACOBI)"
        )

    def __reduce__(self):
        return (type(self), (self.cycle,))


class ExperimentError(CosimConfigError):
    """Invalid experiment settings (stop before start, step not dividing the interval, ...)."""


class CosimError(RobopidError):
    """An FMU returned an error status during a run; the run was stopped and every FMU freed.

    Attributes
    ----------
    component : str
        Name of the component whose FMU failed.
    function : str
        FMI function that failed, e.g. ``"fmi2DoStep"``.
    time_s : float
        Simulation time of the failing call (for ``fmi2DoStep``: the step's start), s.
    status : int
        The FMI status returned (2 discard, 3 error, 4 fatal).
    log_messages : list of str
        The FMU's own log messages (most recent last).
    partial_results : Results or None
        Everything recorded up to the failure.
    """

    def __init__(
        self,
        component: str,
        function: str,
        time_s: float,
        status: int,
        log_messages: Sequence[str] = (),
        partial_results: "Results | None" = None,
    ):
        self.component = component
        self.function = function
        self.time_s = time_s
        self.status = status
        self.log_messages = list(log_messages)
        self.partial_results = partial_results
        label = {2: "discard", 3: "error", 4: "fatal"}.get(status, f"status {status}")
        message = f"component '{component}': {function} returned {label} at t = {time_s:.16g} s"
        if self.log_messages:
            # one line: an FMU's message may hold newlines (pythonfmu: a Python traceback)
            message += "; FMU log: " + " | ".join(" ".join(m.split()) for m in self.log_messages[-5:])
        super().__init__(message)

    def __reduce__(self):  # picklable with its partial results (variants may run in child processes)
        return (
            type(self),
            (self.component, self.function, self.time_s, self.status, self.log_messages, self.partial_results),
        )
