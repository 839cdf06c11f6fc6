"""Grid fast path of the wave block: ``tau_wave`` synthesised ahead in chunks on a step grid.

:class:`GridSynthesis` equals the sum of cosines of :func:`gyrostab.wave.realisation.outputs`
to within 1e-12 of the realisation's RMS at any time; :func:`grid_outputs` is the
:class:`~gyrostab.block.SourceBlock` ``grid_outputs`` of :data:`gyrostab.wave.BLOCK`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np

from .realisation import Realisation, WaveParams, outputs, realisation

__all__ = ["GRID_CHUNK", "GridSynthesis", "grid_synthesis", "grid_outputs"]


#: Samples per chunk of :class:`GridSynthesis` (its basis holds (chunk + 4) x 2 n_components
#: floats). Larger chunks make the product threaded in OpenBLAS, which stalls on a loaded
#: machine; smaller ones pay numpy's per-call cost more often (docs/performance.md).
GRID_CHUNK = 128
#: Bound on the first-order correction error of :class:`GridSynthesis`, relative to the
#: realisation's RMS: a query this close to a grid point uses value + slope there.
_GRID_CORRECTION_ERROR = 1e-14
#: Grid points computed on each side of a chunk for the central-difference slope.
_PAD = 2
#: Chunks per anchor of :class:`GridSynthesis`'s phasors (z of the anchor chunk is computed
#: directly, the others by one rotation from it).
_ANCHOR_SPAN = 64


def _grid_tolerance(rel: Realisation, h: float) -> float:
    """Largest ``|t - grid point|`` [s] served by value + slope (:class:`GridSynthesis`).

    The correction ``value + δ slope`` errs by at most ``½ δ² Σ|a| ω²`` (the neglected second
    order) plus ``δ`` times the slope's error: the five-point difference's truncation
    ``h⁴/30 Σ|a| ω⁵`` and its rounding, ``1.5/h`` times the values' worst-case matrix-product
    rounding ``2 n ε Σ|a|``. ``δ`` is bounded so that both halves stay below half of
    ``_GRID_CORRECTION_ERROR`` RMS (and below ``1e-6 h``).
    """
    a, w = np.abs(rel.amplitudes), rel.frequencies
    budget = 0.5 * _GRID_CORRECTION_ERROR * math.sqrt(rel.variance)
    curvature = float(np.sum(a * w**2))
    rounding = 2 * w.size * np.finfo(float).eps * float(np.sum(a))
    slope_error = h**4 / 30.0 * float(np.sum(a * w**5)) + 1.5 * rounding / h
    return min(1e-6 * h, math.sqrt(2.0 * budget / curvature), budget / slope_error)


class GridSynthesis:
    """``τ_wave(t)`` for a uniform grid ``t = start_time + k h``, synthesised ahead in chunks.

    For the ``"spectrum"`` signal the chunk of samples ``k = c B + j`` (``j < B``,
    ``B = GRID_CHUNK``) is ``Re(E z_c)`` with ``E[j, i] = exp(i ω_i j h)`` (fixed) and
    ``z_c,i = a_i exp(i (ω_i c B h + ψ_i))``: one matrix-vector product per B samples instead
    of n_components cosines per sample. ``z_c`` is computed directly every
    ``_ANCHOR_SPAN`` chunks and rotated from there by the fixed ``exp(i ω_i m B h)`` (and
    the few-ulp rest of ``c B h``). The slope at each sample is the five-point central
    difference of the values (``E`` has two extra rows at each end). A query at
    ``τ = t − start_time`` within ``tol`` of the grid point ``k h`` returns
    ``value_k + (τ − k h) slope_k`` (``tol``, :func:`_grid_tolerance`, keeps the error of
    that correction below ``1e-14`` of the RMS); any other ``t`` (and every other signal)
    is evaluated directly by :func:`outputs`. Agreement with the sum of cosines of eq 2.36:
    within 1e-12 of the RMS (tests/unit/test_wave.py).

    A pure function of ``t``: which chunk is cached never changes a value, so an FMU holding
    one needs no extra state. :attr:`sample` is the same function returning ``[τ_wave(t)]``
    (the :class:`~gyrostab.block.SourceBlock` ``grid_outputs`` callable).

    Parameters
    ----------
    p : WaveParams
    h : float
        Grid step [s], > 0.
    """

    __slots__ = ("p", "h", "tolerance", "sample", "_basis", "_omega", "_amplitudes",
                 "_phases", "_span", "_shift", "_anchor")

    def __init__(self, p: WaveParams, h: float) -> None:
        self.p = p
        self.h = float(h)
        self.tolerance = -1.0  # no grid path
        if p.signal == "spectrum" and p.gain != 0.0:
            rel = realisation(p)
            self._omega = rel.frequencies
            self._amplitudes = rel.amplitudes
            self._phases = rel.phases
            # rows j = -2 .. B + 1 of the chunk: its B samples and two on each side for the slope
            rows = np.arange(-_PAD, GRID_CHUNK + _PAD) * self.h
            rotation = np.exp(1j * np.multiply.outer(rows, self._omega))
            # Re(E z) = sum_i Re(E_i) Re(z_i) - Im(E_i) Im(z_i): columns interleaved as the
            # real and imaginary parts of a complex vector's float view
            basis = np.empty((rows.size, 2 * self._omega.size))
            basis[:, 0::2] = rotation.real
            basis[:, 1::2] = -rotation.imag
            self._basis = basis
            # z of chunk c = z of its anchor chunk A (c = A + m, A a multiple of _ANCHOR_SPAN)
            # times exp(i ω m B h): one complex product per chunk instead of n exponentials
            span = np.arange(_ANCHOR_SPAN) * (GRID_CHUNK * self.h)
            self._span = span.tolist()
            self._shift = np.exp(1j * np.multiply.outer(span, self._omega))
            self.tolerance = _grid_tolerance(rel, self.h)
        self._anchor: tuple[int, np.ndarray | None] = (-1, None)
        self.sample = self.sampler()

    def _fill(self, chunk: int) -> tuple[list[float], list[float]]:
        """Values and slopes of the grid points ``k = chunk B + j``, ``j < B``."""
        anchor, m = divmod(chunk, _ANCHOR_SPAN)
        t_anchor = anchor * _ANCHOR_SPAN * GRID_CHUNK * self.h
        known = self._anchor  # read once: samplers of several instances share this object
        if known[0] != anchor:
            known = self._anchor = (anchor, self._amplitudes * np.exp(
                1j * (self._omega * t_anchor + self._phases)))
        z = known[1] * self._shift[m]
        # the chunk starts at t0 = c B h; t0 - t_anchor is exact (Sterbenz) and differs from the
        # shift's m B h by a few ulp: rotate by that too, to first order (error (ω ε)² ~ 1e-24)
        excess = (chunk * GRID_CHUNK * self.h - t_anchor) - self._span[m]
        if excess != 0.0:
            z = z + (excess * self._omega) * (1j * z)
        v = self._basis @ z.view(np.float64)  # Re(E z), rows j = -2 .. B + 1
        slopes = (v[:-4] - v[4:] + 8.0 * (v[3:-1] - v[1:-3])) * (1.0 / (12.0 * self.h))
        return v[_PAD:-_PAD].tolist(), slopes.tolist()

    def sampler(self) -> Callable[[float], list[float]]:
        """A new closure ``t -> [τ_wave(t)]`` over the chunk in use (class docstring).

        :attr:`sample` is the one every caller of :func:`grid_outputs` shares. The chunk in use
        is one tuple, replaced whole, so callers interleaving (threads included) always read
        a grid index with its own values.
        """
        p, h, tol, start = self.p, self.h, self.tolerance, self.p.start_time
        direct = outputs
        if tol <= 0.0:
            return lambda t: [float(direct(t, p)[0])]
        size = GRID_CHUNK
        offsets = [j * h for j in range(size)]  # j h, as the grid point's time in its chunk
        fill = self._fill
        # (first grid index, start time, values, slopes) of the chunk in use
        empty: list[float] = []
        chunk_in_use: tuple[int, float, list[float], list[float]] = (-2 * size, 0.0, empty, empty)
        after = size  # index in the chunk after the last one served, a hint (>= 1; size: none)

        def sample(t: float) -> list[float]:
            nonlocal chunk_in_use, after
            base, t0, values, slopes = chunk_in_use
            tau = t - start
            j = after
            if j < size:  # stepping on the grid: try the next point first (no division)
                delta = (tau - t0) - offsets[j]
                if -tol <= delta <= tol:  # then k = base + j, as below (tau > 0 since j >= 1)
                    after = j + 1
                    return [values[j] + delta * slopes[j]]
            if tau >= 0.0:
                k = int(tau / h + 0.5)
                j = k - base
                if 0 <= j < size:
                    delta = (tau - t0) - offsets[j]
                    if -tol <= delta <= tol:
                        after = j + 1
                        return [values[j] + delta * slopes[j]]
                else:
                    chunk, j = divmod(k, size)
                    delta = (tau - chunk * size * h) - offsets[j]
                    if -tol <= delta <= tol:
                        values, slopes = fill(chunk)
                        chunk_in_use = (chunk * size, chunk * size * h, values, slopes)
                        after = j + 1
                        return [values[j] + delta * slopes[j]]
            return [float(direct(t, p)[0])]

        return sample

    def __call__(self, t: float) -> float:
        """``τ_wave(t)`` [N·m] (see the class docstring)."""
        return self.sample(t)[0]


@functools.lru_cache(maxsize=8)
def grid_synthesis(p: WaveParams, h: float) -> GridSynthesis:
    """The (cached, by value) :class:`GridSynthesis` of ``p`` for grid step ``h`` [s]."""
    return GridSynthesis(p, h)


def grid_outputs(p: WaveParams, h: float) -> Callable[[float], list[float]]:
    """``t -> [tau_wave(t)]`` for the grid of step ``h`` (the SourceBlock ``grid_outputs``).

    The :attr:`GridSynthesis.sample` of the shared :func:`grid_synthesis`: a caller that
    asks again (another step size and back) finds its chunk still filled.
    """
    return grid_synthesis(p, float(h)).sample
