"""Fixed-step co-simulation algorithm: ordering, initialization and the stepping loop.

Time
----
Communication points are ``t_k = t0 + k*h`` for the integer step counter ``k = 0..N``
(``N = (stop - t0)/h``); time is never accumulated.  A component with ``step_multiple = m``
communicates only at ``k ≡ 0 (mod m)`` and calls ``fmi2DoStep(t_k, m*h)`` (the last step of a run
is shortened so that no step passes ``stop``); between its communication points its inputs keep the
value set at its last communication point and its outputs the value read there (hold).

Data transfer: zero-order hold
------------------------------
Every input is set once per communication point of its component and held constant over the
step ``[t_k, t_k + m h)`` (the FMUs here do not interpolate inputs).  A connection sets
``u = gain * y + offset``, plus the stimuli bound to ``u`` sampled at ``t_k``.  Values are held
as float64; an Integer/Enumeration input receives ``rint(u)``, a Boolean input ``u != 0``
(connections between such variables carry no gain or offset, so they transfer exactly).

:attr:`CouplingScheme.GAUSS_SEIDEL` — outputs brought up to date at ``t_k`` in dependency order
    At each communication point ``t_k``:

    1. read every output that has no direct feedthrough (ModelStructure ``dependencies=""``);
       these are the values at ``t_k`` left by the previous ``fmi2DoStep``;
    2. for the components that have direct-feedthrough outputs, in topological order of their
       feedthrough connections: set the inputs those outputs depend on, then read those outputs
       — without stepping, so they are the outputs *at* ``t_k`` for inputs at ``t_k``;
    3. set every remaining input;
    4. (record, notify observers) and call ``fmi2DoStep(t_k, h)`` on every component.

    Thus every input on ``[t_k, t_{k+1})`` is a function of the outputs *at* ``t_k``: the only
    approximation is the zero-order hold itself, and no connection adds a delay.  Example: a
    plant without feedthrough (``q``) and a controller with feedthrough (``tau(q)``): at ``t_k``
    the plant's ``q(t_k)`` is read, the controller gets ``q(t_k)`` and returns ``tau(t_k)``, and
    the plant steps from ``t_k`` to ``t_{k+1}`` with ``tau(t_k)`` — a sampled-data loop without
    extra delay.  Where no feedthrough exists the two schemes coincide.  A cycle of feedthrough
    outputs (algebraic loop) cannot be ordered and is reported (:class:`AlgebraicLoopError`,
    naming the cycle); it is not solved.

:attr:`CouplingScheme.JACOBI` — all inputs from the previous communication point's outputs
    At each ``t_k``: read all outputs of every component (as left by its previous
    ``fmi2DoStep``), then set all inputs from those values and step every component.  This is
    the semantics of fmpy's SSP loop (``fmpy.ssp.simulation.simulate_ssp``: after all
    ``doStep`` calls, outputs are copied to the connected inputs of the next step), except that
    the first step uses the outputs after initialization where fmpy's connectors start at 0.0
    (``Experiment(start_inputs="zero")`` gives fmpy's start too).
    An output with direct feedthrough is *not* re-evaluated after its inputs change, so every
    feedthrough path adds one communication step of delay: with a plant ``q`` and a feedthrough
    controller, the plant steps over ``[t_k, t_{k+1})`` with ``tau`` computed from ``q(t_{k-1})``.
    Algebraic loops need no special treatment (each is broken by that delay).

Initialization
--------------
For every component: ``fmi2Instantiate``, ``fmi2SetupExperiment(t0, stop)``, set parameters and
start values (before ``fmi2EnterInitializationMode``, the state in which FMI 2.0 allows setting
variables with ``initial = exact`` *or* ``approx``), ``fmi2EnterInitializationMode``; then the
outputs are propagated to the connected inputs once in the Gauss-Seidel dependency order above
(whatever the scheme, so that feedthrough outputs at ``t0`` are consistent), then
``fmi2ExitInitializationMode`` for every component.
"""

from __future__ import annotations

import ctypes
import enum
from typing import Callable, Mapping, Sequence

import numpy as np

from robopid.cosim.connections import Connection
from robopid.cosim.errors import AlgebraicLoopError, CosimConfigError, CosimError
from robopid.cosim.fmu import FmuInstance


class CouplingScheme(enum.Enum):
    """How inputs are computed at a communication point (see the module docstring).

    The values are the spellings scenario files use: ``CouplingScheme("gauss-seidel")``.
    """

    GAUSS_SEIDEL = "gauss-seidel"
    JACOBI = "jacobi"


# ---------------------------------------------------------------------------------------------
# Ordering
# ---------------------------------------------------------------------------------------------


def feedthrough_order(
    component_names: Sequence[str],
    read_outputs: Mapping[str, Sequence[str]],
    dependencies: Mapping[str, Mapping[str, Sequence[str]]],
    connections: Sequence[Connection],
) -> list[str]:
    """Order in which components with direct-feedthrough outputs are evaluated at ``t_k``.

    Parameters
    ----------
    component_names : sequence of str
        All components, in declaration order (ties keep this order).
    read_outputs : mapping of str to sequence of str
        For each component, the outputs the master reads (connected or recorded).
    dependencies : mapping of str to mapping of str to sequence of str
        For each component, each output's direct-feedthrough inputs.
    connections : sequence of Connection

    Returns
    -------
    list of str
        The components having at least one read output with direct feedthrough, such that a
        component comes after every component whose feedthrough output drives one of the
        inputs its own feedthrough outputs depend on.

    Raises
    ------
    AlgebraicLoopError
        If the feedthrough outputs form a cycle; ``cycle`` names ``component.variable`` along it.
    """
    ft_outputs = {
        c: [o for o in read_outputs.get(c, ()) if dependencies[c].get(o)] for c in component_names
    }
    ft_inputs = {c: {i for o in ft_outputs[c] for i in dependencies[c][o]} for c in component_names}
    nodes = [c for c in component_names if ft_outputs[c]]
    edges: dict[str, list[str]] = {c: [] for c in nodes}
    indegree = {c: 0 for c in nodes}
    for conn in connections:
        a, b = conn.from_component, conn.to_component
        if a in edges and b in edges and conn.from_variable in ft_outputs[a] and conn.to_variable in ft_inputs[b]:
            if b not in edges[a]:
                edges[a].append(b)
                indegree[b] += 1
    order: list[str] = []
    ready = [c for c in nodes if indegree[c] == 0]
    while ready:
        c = ready.pop(0)
        order.append(c)
        for b in edges[c]:
            indegree[b] -= 1
            if indegree[b] == 0:
                ready.append(b)
                ready.sort(key=nodes.index)
    if len(order) == len(nodes):
        return order
    cycle = _variable_cycle(nodes, ft_outputs, dependencies, connections)
    if cycle:
        raise AlgebraicLoopError(cycle)
    stuck = [c for c in nodes if c not in order]
    raise CosimConfigError(
        f"components {', '.join(stuck)} depend on each other's feedthrough outputs in a cycle that "
        "is not an algebraic loop at the variable level; the component-level Gauss-Seidel order "
        "cannot handle it (use JACOBI)"
    )


def _variable_cycle(nodes, ft_outputs, dependencies, connections) -> list[str]:
    """A cycle ``[c.y, d.u, d.y2, c.u, ...]`` through feedthrough outputs, or [] if none."""
    graph: dict[str, list[str]] = {}
    for c in nodes:
        for o in ft_outputs[c]:
            for i in dependencies[c][o]:
                graph.setdefault(f"{c}.{i}", []).append(f"{c}.{o}")
    for conn in connections:
        if conn.from_component in ft_outputs and conn.from_variable in ft_outputs[conn.from_component]:
            graph.setdefault(conn.source, []).append(conn.destination)
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str]:
        state[node] = 1
        stack.append(node)
        for nxt in graph.get(node, ()):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return []

    for start in list(graph):
        if start not in state:
            found = visit(start)
            if found:
                # start the report at an output, as users read "a.y -> b.u -> b.y -> a.u"
                outputs = [i for i, n in enumerate(found) if n.split(".", 1)[1] in ft_outputs[n.split(".", 1)[0]]]
                k = outputs[0] if outputs else 0
                return found[k:] + found[:k]
    return []


# ---------------------------------------------------------------------------------------------
# Runtime structures
# ---------------------------------------------------------------------------------------------


def _vr_array(vrs: Sequence[int]):
    return (ctypes.c_uint * max(len(vrs), 1))(*vrs)


TRANSFER_TYPES = ("Real", "Integer", "Enumeration", "Boolean")
"""Variable types the algorithm transfers (all values are held as float64 in its buffer)."""

_CALLS = {  # type -> (FmuInstance attribute for get, for set, FMI name suffix)
    "Real": ("get_real", "set_real", "Real"),
    "Integer": ("get_integer", "set_integer", "Integer"),
    "Enumeration": ("get_integer", "set_integer", "Integer"),
    "Boolean": ("get_boolean", "set_boolean", "Boolean"),
}


def _double_ptr(buffer, offset_items: int):
    return ctypes.cast(ctypes.byref(buffer, 8 * offset_items), ctypes.POINTER(ctypes.c_double))


class _ReadOp:
    """One ``fmi2Get<Type>`` call filling consecutive slots of the value buffer.

    Real values are written straight into the buffer; Integer/Boolean ones into a C int buffer
    (``view``) that is then copied into the slots (``dest``).
    """

    def __init__(self, instance: FmuInstance, type_name: str, vrs, first_slot: int, value_buffer, values):
        get_name, _, suffix = _CALLS[type_name]
        self.fn = getattr(instance, get_name)
        self.fname = "fmi2Get" + suffix
        self.vr = _vr_array(vrs)
        self.n = len(vrs)
        if type_name == "Real":
            self.ptr = _double_ptr(value_buffer, first_slot)
            self.view = None
            self.dest = None
        else:
            buffer = (ctypes.c_int * self.n)()
            self.ptr = buffer
            self.view = np.frombuffer(buffer, dtype=np.intc)
            self.dest = values[first_slot : first_slot + self.n]


class _InputGroup:
    """Inputs of one component and type, set by one ``fmi2Set<Type>`` call.

    ``values = take(buffer_values, src) * gain + bias[k]``; Integer inputs get ``rint(values)``,
    Boolean inputs ``values != 0``.  When Real sources are consecutive slots with unit gain and no
    bias, the call reads straight from the master's value buffer (``direct``: no copy).
    """

    def __init__(self, instance, type_name, vrs, src, gain, bias, value_buffer, values, allow_direct=True):
        n = len(vrs)
        _, set_name, suffix = _CALLS[type_name]
        self.fn = getattr(instance, set_name)
        self.fname = "fmi2Set" + suffix
        self.n = n
        self.vr = _vr_array(vrs)
        self.src = np.asarray(src, dtype=np.intp)
        self.gain = None if np.all(np.asarray(gain) == 1.0) else np.asarray(gain, dtype=float)
        self.bias = bias  # (N+1, n) array or None (all zero)
        self.boolean = type_name == "Boolean"
        zero_slot = len(values) - 1
        self.direct = (  # (not for a multi-rate component: its inputs must keep their value)
            allow_direct
            and type_name == "Real"
            and n > 0
            and self.gain is None
            and bias is None
            and bool(np.all(self.src != zero_slot))
            and bool(np.all(np.diff(self.src) == 1))
        )
        if self.direct:
            first = int(self.src[0])
            self.ptr = _double_ptr(value_buffer, first)
            self.values = values[first : first + n]
            self.int_view = None
        else:
            buffer = (ctypes.c_double * max(n, 1))()
            self.values = np.frombuffer(buffer, dtype=np.float64, count=n)
            if type_name == "Real":
                self.ptr = _double_ptr(buffer, 0)
                self.int_view = None
            else:
                int_buffer = (ctypes.c_int * max(n, 1))()
                self.ptr = int_buffer
                self.int_view = np.frombuffer(int_buffer, dtype=np.intc, count=n)
            self._keep = buffer


class _Unit:
    """Runtime of one component: instance, read operations and input groups."""

    def __init__(self, index, instance: FmuInstance, step_multiple: int):
        self.index = index
        self.instance = instance
        self.name = instance.name
        self.m = step_multiple
        self.handle = instance.handle
        self.do_step = instance.do_step


class FixedStepAlgorithm:
    """Fixed communication step algorithm over instantiated FMUs (see the module docstring).

    Parameters
    ----------
    instances : sequence of FmuInstance
        One per component, in declaration order.
    step_multiples : sequence of int
        Per component: steps every that many base steps.
    connections : sequence of Connection
        Checked connections (Real, Integer, Enumeration or Boolean; equal types at both ends).
    input_bias : mapping of (str, str) to ndarray, shape (N+1,)
        Per (component, input): the stimuli summed on the grid (added to the connection value).
    read_outputs : mapping of str to sequence of str
        Per component: the outputs read at every communication point (connected or recorded).
    scheme : CouplingScheme
    start_s, step_size_s : float
    n_steps : int
        N, the number of base steps.
    zero_start : bool
        fmpy's ``simulate_ssp`` start (``Experiment(start_inputs="zero")``, Jacobi only): no
        propagation at initialization, every connected input 0.0 at ``k = 0``.
    """

    def __init__(
        self,
        instances: Sequence[FmuInstance],
        step_multiples: Sequence[int],
        connections: Sequence[Connection],
        input_bias: Mapping[tuple[str, str], np.ndarray],
        read_outputs: Mapping[str, Sequence[str]],
        scheme: CouplingScheme,
        start_s: float,
        step_size_s: float,
        n_steps: int,
        zero_start: bool = False,
    ):
        self.scheme = CouplingScheme(scheme)
        #: fmpy's simulate_ssp semantics: no propagation at initialization, connected inputs
        #: 0.0 at k = 0 (Jacobi only; see the module docstring).
        self.zero_start = bool(zero_start)
        if self.zero_start and self.scheme is not CouplingScheme.JACOBI:
            raise CosimConfigError("zero_start (fmpy's simulate_ssp semantics) needs the Jacobi scheme")
        self.start_s = float(start_s)
        self.step_size_s = float(step_size_s)
        self.n_steps = int(n_steps)
        names = [inst.name for inst in instances]
        self.units = [_Unit(i, inst, m) for i, (inst, m) in enumerate(zip(instances, step_multiples))]
        by_name = {u.name: u for u in self.units}
        deps = {inst.name: inst.description.output_dependencies for inst in instances}
        if self.scheme is CouplingScheme.GAUSS_SEIDEL:
            self.gauss_seidel_order = feedthrough_order(names, read_outputs, deps, connections)
        else:
            try:
                self.gauss_seidel_order = feedthrough_order(names, read_outputs, deps, connections)
            except CosimConfigError:  # Jacobi runs loops; initialize them in declaration order
                self.gauss_seidel_order = [
                    n for n in names if any(deps[n].get(o) for o in read_outputs.get(n, ()))
                ]
        self._order_units = [by_name[c] for c in self.gauss_seidel_order]
        self._init_order_units = self._order_units

        # --- output slots: per component and type, [non-feedthrough | feedthrough] contiguous ---
        self.slot: dict[str, int] = {}
        plan = []
        total = 0
        for unit in self.units:
            variables = unit.instance.description.variables
            outs = list(read_outputs.get(unit.name, ()))
            entries = []
            for type_name in ("Real", "Integer", "Enumeration", "Boolean"):
                typed = [o for o in outs if variables[o].type == type_name]
                nonft = [o for o in typed if not deps[unit.name].get(o)]
                ft = [o for o in typed if deps[unit.name].get(o)]
                entries.append((type_name, nonft, ft, total))
                for o in nonft + ft:
                    self.slot[f"{unit.name}.{o}"] = total
                    total += 1
            plan.append(entries)
            unit.ft_inputs = {i for o in outs if deps[unit.name].get(o) for i in deps[unit.name][o]}
        self.zero_slot = total
        self._buffer = (ctypes.c_double * (total + 1))()
        self.values = np.frombuffer(self._buffer, dtype=np.float64)
        for unit, entries in zip(self.units, plan):
            inst = unit.instance
            variables = inst.description.variables
            unit.reads_nonft, unit.reads_ft, unit.reads_all = [], [], []
            for type_name, nonft, ft, first in entries:
                vr = [variables[o].value_reference for o in nonft + ft]
                if nonft:
                    unit.reads_nonft.append(_ReadOp(inst, type_name, vr[: len(nonft)], first, self._buffer, self.values))
                if ft:
                    unit.reads_ft.append(
                        _ReadOp(inst, type_name, vr[len(nonft):], first + len(nonft), self._buffer, self.values)
                    )
                if vr:
                    unit.reads_all.append(_ReadOp(inst, type_name, vr, first, self._buffer, self.values))

        # --- inputs: per component and type: feedthrough-relevant / other / all ---
        source_of = {(c.to_component, c.to_variable): c for c in connections}
        driven: dict[str, list[str]] = {u.name: [] for u in self.units}
        for comp, var in list(source_of) + list(input_bias):
            if var not in driven[comp]:
                driven[comp].append(var)
        grid_len = self.n_steps + 1
        self.input_view: dict[str, tuple[np.ndarray, int]] = {}  # "c.u" -> (values set, position)
        for unit in self.units:
            variables = unit.instance.description.variables
            unit.sets_ft, unit.sets_other, unit.sets_all = [], [], []
            for type_name in ("Real", "Integer", "Enumeration", "Boolean"):
                names_in = [i for i in driven[unit.name] if variables[i].type == type_name]
                ft_in = [i for i in names_in if i in unit.ft_inputs]
                other_in = [i for i in names_in if i not in unit.ft_inputs]
                groups = [(ft_in, unit.sets_ft), (other_in, unit.sets_other)]  # (also initialization)
                if self.scheme is CouplingScheme.JACOBI:
                    groups.append((ft_in + other_in, unit.sets_all))
                for names_g, target in groups:
                    if not names_g:
                        continue
                    vrs, src, gain = [], [], []
                    biased = [
                        j for j, name in enumerate(names_g)
                        if (unit.name, name) in input_bias
                        or getattr(source_of.get((unit.name, name)), "offset", 0.0)
                    ]
                    bias = np.zeros((grid_len, len(names_g))) if biased else None
                    for j, name in enumerate(names_g):
                        vrs.append(variables[name].value_reference)
                        conn = source_of.get((unit.name, name))
                        if conn is not None:
                            src.append(self.slot[conn.source])
                            gain.append(conn.factor)
                            if conn.offset:
                                bias[:, j] += conn.offset
                        else:
                            src.append(self.zero_slot)
                            gain.append(1.0)
                        extra = input_bias.get((unit.name, name))
                        if extra is not None:
                            bias[:, j] += extra
                    group = _InputGroup(unit.instance, type_name, vrs, src, gain, bias,
                                        self._buffer, self.values, allow_direct=unit.m == 1)
                    target.append(group)
                    used = (target is unit.sets_all) == (self.scheme is CouplingScheme.JACOBI)
                    if used:
                        for pos, name in enumerate(names_g):
                            self.input_view[f"{unit.name}.{name}"] = (group.values, pos)
            unit.size = self.step_size_s * unit.m
        self._readers_nonft = [u for u in self.units if u.reads_nonft]
        self._readers_all = [u for u in self.units if u.reads_all]
        self._setters_other = [u for u in self.units if u.sets_other]
        self._setters_all = [u for u in self.units if u.sets_all]

    # -----------------------------------------------------------------------------------------

    def _fail(self, unit: _Unit, function: str, status: int, time_s: float):
        unit.instance.note_failure(status)
        raise CosimError(unit.name, function, time_s, status, list(unit.instance.log_messages))

    def _set(self, unit: _Unit, groups: Sequence[_InputGroup], k: int) -> None:
        for group in groups:
            if not group.direct:
                vals = group.values
                self.values.take(group.src, out=vals)
                if group.gain is not None:
                    vals *= group.gain
                if group.bias is not None:
                    vals += group.bias[k]
                if group.int_view is not None:
                    group.int_view[:] = (vals != 0) if group.boolean else np.rint(vals)
            status = group.fn(unit.handle, group.vr, group.n, group.ptr)
            if status > 1:
                self._fail(unit, group.fname, status, self.start_s + k * self.step_size_s)

    def _read(self, unit: _Unit, ops: Sequence[_ReadOp], k: int) -> None:
        for op in ops:
            status = op.fn(unit.handle, op.vr, op.n, op.ptr)
            if status > 1:
                self._fail(unit, op.fname, status, self.start_s + k * self.step_size_s)
            if op.view is not None:
                op.dest[:] = op.view

    def update_gauss_seidel(self, k: int, order: Sequence[_Unit] | None = None) -> None:
        """Phases 1-3 of Gauss-Seidel at step ``k`` for the components communicating at ``k``.

        (At the final point ``k = N`` every component communicates: its last step ended there.)
        """
        order = self._order_units if order is None else order
        last = k == self.n_steps
        for unit in self._readers_nonft:
            if k % unit.m == 0 or last:
                self._read(unit, unit.reads_nonft, k)
        for unit in order:
            if k % unit.m == 0 or last:
                self._set(unit, unit.sets_ft, k)
                self._read(unit, unit.reads_ft, k)
        for unit in self._setters_other:
            if k % unit.m == 0 or last:
                self._set(unit, unit.sets_other, k)

    def update_jacobi(self, k: int) -> None:
        """Read all outputs, then set all inputs, for the components communicating at ``k``.

        With :attr:`zero_start`, ``k = 0`` reads nothing and sets every connected input to 0.0.
        """
        if k == 0 and self.zero_start:
            self.values[:] = 0.0
            for unit in self._setters_all:
                self._set(unit, unit.sets_all, 0)
            return
        last = k == self.n_steps
        for unit in self._readers_all:
            if k % unit.m == 0 or last:
                self._read(unit, unit.reads_all, k)
        for unit in self._setters_all:
            if k % unit.m == 0 or last:
                self._set(unit, unit.sets_all, k)

    def initialize_propagation(self) -> None:
        """Propagate outputs to inputs at t0 (in initialization mode), Gauss-Seidel order.

        (With JACOBI and an algebraic loop: once, in declaration order. With :attr:`zero_start`:
        nothing, as in fmpy's simulate_ssp.)
        """
        if self.zero_start:
            return
        self.update_gauss_seidel(0, self._init_order_units)

    def update(self, k: int) -> None:
        """Bring inputs up to date at communication point ``k`` (scheme-dependent)."""
        if self.scheme is CouplingScheme.JACOBI:
            self.update_jacobi(k)
        else:
            self.update_gauss_seidel(k)

    def step(self, k: int) -> None:
        """``fmi2DoStep(t_k, m h)`` for every component communicating at ``k``."""
        t = self.start_s + k * self.step_size_s
        for unit in self.units:
            if k % unit.m == 0:
                size = unit.size if k + unit.m <= self.n_steps else (self.n_steps - k) * self.step_size_s
                status = unit.do_step(unit.handle, t, size, 1)
                if status > 1:
                    self._fail(unit, "fmi2DoStep", status, t)

    def run(
        self,
        record: Callable[[int], None] | None,
        record_every: int,
        step_complete: Callable[[int, float], None] | None,
    ) -> None:
        """Steps k = 0..N-1, then the final update at N.

        ``record(k)`` is called at every ``k`` with ``k % record_every == 0`` and at ``k = N``,
        after the inputs at ``t_k`` are set (before stepping); ``step_complete(k + 1, t_{k+1})``
        after each step.
        """
        n = self.n_steps
        update = self.update_jacobi if self.scheme is CouplingScheme.JACOBI else self.update_gauss_seidel
        step = self.step
        t0, h = self.start_s, self.step_size_s
        for k in range(n):
            update(k)
            if record is not None and k % record_every == 0:
                record(k)
            step(k)
            if step_complete is not None:
                step_complete(k + 1, t0 + (k + 1) * h)
        update(n)
        if record is not None:
            record(n)


__all__ = ["CouplingScheme", "FixedStepAlgorithm", "feedthrough_order", "TRANSFER_TYPES"]
