"""Signals that drive FMU inputs, sampled once for the whole time grid before a run.

Every signal has ``sample(times, step_size_s) -> ndarray`` returning its value at each
communication point ``t_k = t0 + k*h`` (shape ``(len(times),)``).  The master adds the sampled
values to the input they are bound to (see :class:`robopid.cosim.master.System`): on an input
without a connection the signal *is* the input, on a connected input it is added to the
connection's value (e.g. measurement noise on ``q``).  Between communication points the input is
held (zero-order hold), as every other input.

Every signal of this module also has a plain-data form, ``{"kind": ..., "fields": {...}}`` with the
field names of a scenario file's ``[[stimuli]]`` table (docs/scenario-format.md): `Signal.to_plain`
and :func:`signal_from_plain`, the pair a variant's JSON job goes through
(:mod:`robopid.runs.jobs`).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from robopid.cosim.errors import CosimConfigError


class StimulusError(CosimConfigError):
    """Invalid stimulus definition or table file."""


class Signal:
    """Base class: a scalar function of time sampled on the communication grid.

    ``kind`` and ``plain_fields`` (plain field name -> attribute) give the plain-data form of the
    signals of this module; a subclass without them has none.
    """

    kind: ClassVar[str] = ""
    plain_fields: ClassVar[Mapping[str, str]] = {}

    def sample(self, times: np.ndarray, step_size_s: float) -> np.ndarray:  # pragma: no cover
        """Values at ``times`` (s), shape ``(len(times),)``."""
        raise NotImplementedError

    def to_plain(self) -> dict:
        """``{"kind": str, "fields": {name: number, str, None or list of numbers}}``, JSON data;
        :func:`signal_from_plain` gives back an equal signal. Times in s, frequencies in Hz."""
        if not self.kind:
            raise StimulusError(f"{type(self).__name__} has no plain-data form (not a signal of robopid.cosim.stimuli)")
        fields_ = {}
        for name, attribute in self.plain_fields.items():
            value = getattr(self, attribute)
            fields_[name] = [float(v) for v in value] if isinstance(value, tuple) else value
        return {"kind": self.kind, "fields": fields_}


@dataclass(frozen=True)
class Constant(Signal):
    """``value`` at all times."""

    kind: ClassVar[str] = "constant"
    plain_fields: ClassVar[Mapping[str, str]] = {"value": "value"}

    value: float

    def sample(self, times, step_size_s):
        return np.full(len(times), float(self.value))


@dataclass(frozen=True)
class Step(Signal):
    """``before`` for t < ``time_s``, ``after`` for t ≥ ``time_s``."""

    kind: ClassVar[str] = "step"
    plain_fields: ClassVar[Mapping[str, str]] = {"time": "time_s", "after": "after", "before": "before"}

    time_s: float
    before: float = 0.0
    after: float = 1.0

    def sample(self, times, step_size_s):
        return np.where(np.asarray(times) >= self.time_s, float(self.after), float(self.before))


@dataclass(frozen=True)
class Ramp(Signal):
    """``offset`` until ``start_s``, then ``offset + slope*(t - start_s)``, held after ``stop_s``."""

    kind: ClassVar[str] = "ramp"
    plain_fields: ClassVar[Mapping[str, str]] = {"slope": "slope", "start_time": "start_s", "stop_time": "stop_s", "offset": "offset"}

    slope: float
    start_s: float = 0.0
    offset: float = 0.0
    stop_s: float = math.inf

    def sample(self, times, step_size_s):
        t = np.clip(np.asarray(times, dtype=float), self.start_s, self.stop_s)
        return self.offset + self.slope * (t - self.start_s)


@dataclass(frozen=True)
class Sine(Signal):
    """``offset + amplitude * sin(2π frequency_hz t + phase_rad)``."""

    kind: ClassVar[str] = "sine"
    plain_fields: ClassVar[Mapping[str, str]] = {"amplitude": "amplitude", "frequency_hz": "frequency_hz", "phase": "phase_rad", "offset": "offset"}

    amplitude: float
    frequency_hz: float
    phase_rad: float = 0.0
    offset: float = 0.0

    def sample(self, times, step_size_s):
        t = np.asarray(times, dtype=float)
        return self.offset + self.amplitude * np.sin(2.0 * np.pi * self.frequency_hz * t + self.phase_rad)


@dataclass(frozen=True)
class Table(Signal):
    """Tabulated signal: ``values`` at ``times_s``, interpolated ``'linear'`` or ``'previous'`` (ZOH).

    Before the first / after the last time the first / last value is held.
    """

    kind: ClassVar[str] = "table"
    plain_fields: ClassVar[Mapping[str, str]] = {"times": "times_s", "values": "values", "interpolation": "interpolation"}

    times_s: tuple[float, ...]
    values: tuple[float, ...]
    interpolation: str = "linear"
    source: str = field(default="table", compare=False)

    def __post_init__(self):
        t = np.asarray(self.times_s, dtype=float)
        v = np.asarray(self.values, dtype=float)
        if t.ndim != 1 or t.shape != v.shape or len(t) == 0:
            raise StimulusError(
                f"{self.source}: times and values must be 1-D of equal non-zero length, got {t.shape} and {v.shape}"
            )
        if np.any(np.diff(t) < 0) or not np.all(np.isfinite(t)):
            raise StimulusError(f"{self.source}: time column must be finite and non-decreasing")
        if self.interpolation not in ("linear", "previous"):
            raise StimulusError(
                f"{self.source}: interpolation {self.interpolation!r}, expected 'linear' or 'previous'"
            )

    @classmethod
    def from_csv(cls, path: str | os.PathLike, column: str | None = None, interpolation: str = "linear"):
        """Read a CSV with a header ``time,<name>,...``; ``column`` picks a value column (default: the 2nd)."""
        path = Path(path)
        try:
            with open(path, newline="") as handle:
                rows = list(csv.reader(handle))
        except OSError as exc:
            raise StimulusError(f"{path}: cannot read stimulus table: {exc.strerror}") from None
        if len(rows) < 2:
            raise StimulusError(f"{path}: expected a header 'time,value,...' and at least one row")
        header = [h.strip() for h in rows[0]]
        if header[0] != "time" or len(header) < 2:
            raise StimulusError(f"{path}: first column must be 'time' with a value column after it, got {header}")
        if column is None:
            index = 1
        elif column in header[1:]:
            index = header.index(column)
        else:
            raise StimulusError(f"{path}: no column {column!r} (columns: {', '.join(header[1:])})")
        times, values = [], []
        for line_no, row in enumerate(rows[1:], start=2):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                times.append(float(row[0]))
                values.append(float(row[index]))
            except (ValueError, IndexError):
                raise StimulusError(f"{path}, line {line_no}: expected numbers in columns 'time' and "
                                    f"{header[index]!r}, got {row}") from None
        return cls(tuple(times), tuple(values), interpolation, source=str(path))

    def sample(self, times, step_size_s):
        t = np.asarray(self.times_s, dtype=float)
        v = np.asarray(self.values, dtype=float)
        x = np.asarray(times, dtype=float)
        if self.interpolation == "linear":
            return np.interp(x, t, v)
        index = np.searchsorted(t, x, side="right") - 1
        return v[np.clip(index, 0, len(v) - 1)]


@dataclass(frozen=True)
class GaussianNoise(Signal):
    """Band-limited Gaussian noise, reproducible from ``seed``.

    One white sample ``w_k ~ N(mean, std²)`` is drawn per communication point from
    ``numpy.random.default_rng(seed)``, then filtered:

    * ``filter=None`` or ``"none"`` (or ``cutoff_hz=None``): white, ``n_k = w_k``;
    * ``'first_order'``: ``n_k = a n_{k-1} + (1-a) w_k``, ``a = exp(-2π cutoff_hz h)``, ``n_{-1} = mean``;
    * ``'butterworth'``: a digital Butterworth low-pass of ``order`` (scipy.signal.butter,
      cutoff in Hz at sampling rate 1/h), initial state at steady state for ``mean``.

    Both filters have unit DC gain, so ``std`` is that of the white sequence; the filtered
    noise has a smaller standard deviation (≈ std·sqrt(π cutoff_hz h) for the first-order filter
    when cutoff_hz·h ≪ 1).  The same seed, grid and settings give the same sequence.
    """

    kind: ClassVar[str] = "noise"
    plain_fields: ClassVar[Mapping[str, str]] = {"std": "std", "cutoff_hz": "cutoff_hz", "seed": "seed", "mean": "mean", "filter": "filter",
                    "order": "order"}

    std: float
    cutoff_hz: float | None = None
    seed: int = 0
    filter: str | None = "first_order"
    order: int = 2
    mean: float = 0.0

    def __post_init__(self):
        if not (self.std >= 0 and math.isfinite(self.std)):
            raise StimulusError(f"GaussianNoise: std must be finite and >= 0, got {self.std!r}")
        if self.filter not in (None, "none", "first_order", "butterworth"):
            raise StimulusError(
                f"GaussianNoise: filter {self.filter!r}, expected None, 'first_order' or 'butterworth'"
            )
        if self.cutoff_hz is not None and not self.cutoff_hz > 0:
            raise StimulusError(f"GaussianNoise: cutoff_hz must be > 0, got {self.cutoff_hz!r}")

    def sample(self, times, step_size_s):
        rng = np.random.default_rng(self.seed)
        white = self.mean + self.std * rng.standard_normal(len(times))
        if self.cutoff_hz is None or self.filter in (None, "none"):
            return white
        nyquist = 0.5 / step_size_s
        if self.cutoff_hz >= nyquist:
            raise StimulusError(
                f"GaussianNoise: cutoff_hz = {self.cutoff_hz:g} Hz must be below the Nyquist "
                f"frequency 1/(2h) = {nyquist:g} Hz"
            )
        from scipy import signal as sps

        if self.filter == "first_order":
            a = math.exp(-2.0 * math.pi * self.cutoff_hz * step_size_s)
            b_coef, a_coef = np.array([1.0 - a]), np.array([1.0, -a])
        else:
            b_coef, a_coef = sps.butter(self.order, self.cutoff_hz, btype="low", fs=1.0 / step_size_s)
        zi = sps.lfilter_zi(b_coef, a_coef) * self.mean
        filtered, _ = sps.lfilter(b_coef, a_coef, white, zi=zi)
        return filtered


#: kind -> signal class, for :func:`signal_from_plain`
KINDS: dict[str, type[Signal]] = {cls.kind: cls for cls in (Constant, Step, Ramp, Sine, Table, GaussianNoise)}
_INTEGER_FIELDS = ("seed", "order")


def signal_from_plain(kind: str, fields: Mapping, source: str | None = None) -> Signal:
    """The signal of ``Signal.to_plain``'s ``kind`` and ``fields`` (absent fields take the class's
    defaults); ``source`` names a table in its errors.

    Raises
    ------
    StimulusError
        Unknown kind or field, or values the signal refuses (one line naming them).
    """
    cls = KINDS.get(kind)
    if cls is None:
        raise StimulusError(f"unknown stimulus kind {kind!r}; expected one of {', '.join(KINDS)}")
    unknown = sorted(set(fields) - set(cls.plain_fields))
    if unknown:
        raise StimulusError(f"{kind} stimulus: unknown field(s) {unknown}; expected {', '.join(cls.plain_fields)}")
    kwargs = {}
    for name, attribute in cls.plain_fields.items():
        if name not in fields:
            continue
        value = fields[name]
        if value is None or isinstance(value, str):
            kwargs[attribute] = value
        elif name in _INTEGER_FIELDS:
            kwargs[attribute] = int(value)
        elif isinstance(value, (list, tuple)):
            kwargs[attribute] = tuple(float(v) for v in value)
        else:
            kwargs[attribute] = float(value)
    if cls is Table and source is not None:
        kwargs["source"] = source
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a required field missing
        raise StimulusError(f"{kind} stimulus: {exc}") from None


__all__ = [
    "KINDS",
    "signal_from_plain",
    "Signal",
    "Constant",
    "Step",
    "Ramp",
    "Sine",
    "Table",
    "GaussianNoise",
    "StimulusError",
]
