"""Reference signals as CasADi expressions of time, chosen by name from data.

Design files select a reference by ``kind`` and numbers; nothing is evaluated
from text.  Derivatives are taken by automatic differentiation, so a
controller that needs ``r', r''`` gets them exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca

__all__ = ["ReferenceSpec", "reference_expression", "reference_derivatives", "csv_reference", "schroeder_phases"]


@dataclass(frozen=True)
class ReferenceSpec:
    """A reference signal chosen from a small library.

    Attributes
    ----------
    kind : {"constant", "sine", "cosine", "chirp", "smooth_steps", "step", "multisine", "samples"}
        ``sine``/``cosine``: ``offset + amplitude * sin|cos(2 pi frequency t + phase)``.
        ``chirp``: ``offset + amplitude * sin(2 pi (f0 t + (f1 - f0) t^2 / (2 duration)))``
        (linear sweep from ``frequency`` = f0 to ``frequency_end`` = f1 over ``duration``).
        ``smooth_steps``: a sum of smooth steps ``levels[i] * s((t - times[i]) / rise)``
        with ``s(x) = (1 + tanh(x)) / 2`` applied to the increments.
    amplitude, frequency, phase, offset : float
        In SI units (frequency in Hz, phase in rad).
    frequency_end, duration : float
        Chirp sweep end frequency [Hz] and sweep duration [s].
    times, levels : tuple of float
        Step times [s] and the level reached after each step.
    rise : float
        Smooth-step time constant [s].
    step_time : float
        ``step``: ``offset`` before ``step_time``, ``offset + amplitude`` from then on (a hard step).
    amplitudes, frequencies, phases : tuple of float
        ``multisine``: ``offset + sum_k amplitudes[k] sin(2 pi frequencies[k] t + phases[k])``
        (``phases`` empty: Schroeder phases, :func:`schroeder_phases`).
    sample_times, sample_values : tuple of float
        ``samples``: linear interpolation of a logged signal (a CSV column, see
        :func:`csv_reference`), held at the end values outside the samples.
    """

    kind: str = "sine"
    amplitude: float = 1.0
    frequency: float = 1.0
    phase: float = 0.0
    offset: float = 0.0
    frequency_end: float = 1.0
    duration: float = 1.0
    times: tuple[float, ...] = field(default_factory=tuple)
    levels: tuple[float, ...] = field(default_factory=tuple)
    rise: float = 0.5
    step_time: float = 0.0
    amplitudes: tuple[float, ...] = field(default_factory=tuple)
    frequencies: tuple[float, ...] = field(default_factory=tuple)
    phases: tuple[float, ...] = field(default_factory=tuple)
    sample_times: tuple[float, ...] = field(default_factory=tuple)
    sample_values: tuple[float, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        kinds = ("constant", "sine", "cosine", "chirp", "smooth_steps", "step", "multisine", "samples")
        if self.kind not in kinds:
            raise ValueError(f"reference kind must be one of {kinds}, got {self.kind!r}")
        if len(self.times) != len(self.levels):
            raise ValueError("reference times and levels must have the same length")
        if self.kind == "smooth_steps" and not self.rise > 0:
            raise ValueError("reference rise must be positive")
        if self.kind == "multisine":
            if not self.frequencies or len(self.amplitudes) != len(self.frequencies):
                raise ValueError("a multisine needs as many amplitudes as frequencies (at least one)")
            if self.phases and len(self.phases) != len(self.frequencies):
                raise ValueError("multisine phases must be empty (Schroeder) or one per frequency")
        if self.kind == "samples":
            if len(self.sample_times) < 2 or len(self.sample_times) != len(self.sample_values):
                raise ValueError("a sampled reference needs at least two (time, value) samples")
            if any(b <= a for a, b in zip(self.sample_times, self.sample_times[1:])):
                raise ValueError("sampled reference times must increase strictly")


def schroeder_phases(k: int) -> tuple[float, ...]:
    """Schroeder's low-crest-factor phases ``-pi j (j - 1) / k`` for ``j = 1..k``."""
    return tuple(-math.pi * j * (j - 1) / k for j in range(1, k + 1))


def csv_reference(path: str, column: str, *, time_column: str = "t", scale: float = 1.0,
                  offset: float = 0.0) -> ReferenceSpec:
    """A reference that follows a column of a CSV log (read as data by :func:`idkit.identification.logs.read_log`).

    Parameters
    ----------
    path : str
        The CSV file.
    column : str
        The column to follow.
    time_column : str
        The time column [s].
    scale, offset : float
        ``r(t) = offset + scale * column(t)``.

    Raises
    ------
    DataError
        Missing file or column, non-numeric or non-increasing time (from ``read_log``).
    """
    from idkit.errors import DataError
    from idkit.identification.logs import read_log

    log = read_log(path, time_column=time_column, required=[column], min_samples=2)
    t = [float(v) for v in log.time]
    y = [offset + scale * float(v) for v in log.columns[column]]
    if len(t) < 2:
        raise DataError("a reference needs at least two rows", file=path, column=column)
    return ReferenceSpec(kind="samples", sample_times=tuple(t), sample_values=tuple(y))


def reference_expression(spec: ReferenceSpec, t: ca.SX) -> ca.SX:
    """The reference as an expression of the time symbol ``t``."""
    w = 2 * ca.pi * spec.frequency
    if spec.kind == "constant":
        return ca.SX(spec.offset) + 0 * t
    if spec.kind == "sine":
        return spec.offset + spec.amplitude * ca.sin(w * t + spec.phase)
    if spec.kind == "cosine":
        return spec.offset + spec.amplitude * ca.cos(w * t + spec.phase)
    if spec.kind == "chirp":
        f0, f1, T = spec.frequency, spec.frequency_end, spec.duration
        tt = ca.fmin(t, T)
        ph = 2 * ca.pi * (f0 * tt + (f1 - f0) * tt**2 / (2 * T))
        # beyond the sweep, keep the final frequency
        ph = ph + ca.if_else(t > T, 2 * ca.pi * f1 * (t - T), 0.0)
        return spec.offset + spec.amplitude * ca.sin(ph)
    if spec.kind == "step":
        return spec.offset + spec.amplitude * ca.if_else(t >= spec.step_time, 1.0, 0.0)
    if spec.kind == "multisine":
        ph = spec.phases or schroeder_phases(len(spec.frequencies))
        out = ca.SX(spec.offset) + 0 * t
        for a, f, p in zip(spec.amplitudes, spec.frequencies, ph):
            out = out + a * ca.sin(2 * ca.pi * f * t + p)
        return out
    if spec.kind == "samples":
        ts, vs = list(spec.sample_times), list(spec.sample_values)
        tt = ca.fmin(ca.fmax(t, ts[0]), ts[-1])
        return ca.pw_lin(tt, ca.DM(ts), ca.DM(vs))
    # smooth_steps
    out = ca.SX(spec.offset) + 0 * t
    prev = spec.offset
    for ti, li in zip(spec.times, spec.levels):
        out = out + (li - prev) * 0.5 * (1 + ca.tanh((t - ti) / spec.rise))
        prev = li
    return out


def reference_derivatives(spec: ReferenceSpec, t: ca.SX, order: int) -> list[ca.SX]:
    """``[r, r', ..., r^(order)]`` by automatic differentiation.

    Parameters
    ----------
    spec : ReferenceSpec
        The reference.
    t : SX
        The time symbol.
    order : int
        Highest derivative wanted (0: the reference alone).

    Returns
    -------
    list of SX
        ``order + 1`` expressions of ``t``.
    """
    out = [reference_expression(spec, t)]
    for _ in range(order):
        out.append(ca.jacobian(out[-1], t))
    return out
