"""``tau_wave`` of a whole run on a step grid, made ahead: nonuniform FFT and interpolation.

The fast reference (one run or a batch of runs) needs the wave torque at every step
``t_k = k h`` of the horizon; it does not depend on the state, so it is made ahead here, in
chunks, by :class:`WaveAhead`. For the ``"spectrum"`` signal the sum of cosines of eq 2.36,
``tau(s) = Re sum_i c_i exp(i w_i s)`` (``c_i = a_i exp(i psi_i)``, ``s = t - start_time``), is
band-limited to ``omega_max`` (2 Hz by default) while the grid samples it at 1 kHz, so:

1. coarse samples, one every ``m`` grid steps (:func:`coarse_steps`: the highest component
   advances at most ``COARSE_PHASE`` between two), are computed for the whole run
   by a type-1 nonuniform FFT (Gaussian gridding, Greengard & Lee 2004: each component
   spread over ``2 SPREAD`` points of a grid ``OVERSAMPLING`` times finer than the coarse
   samples, one FFT, deconvolution by the Gaussian's Fourier coefficients): O(n log n + n_i)
   per run instead of n_i cosines per sample;
2. every grid sample is the Lagrange interpolant of degree ``TAPS - 1`` through the ``TAPS``
   coarse samples around it (a fixed polyphase matrix: one small matrix product per chunk of
   ``AHEAD_CHUNK`` coarse samples, the same shapes for every chunk and every caller).

Error: the gridding's truncation and aliasing terms are ``exp(-pi SPREAD (R - 1/2)/R)`` and
``exp(-pi SPREAD (R - 1)/(R - 1/2))`` of ``sum |c_i|`` (R = ``OVERSAMPLING``), below 1e-14;
the interpolation's is ``max |prod (x - j)| / TAPS! (w_max m h)^TAPS`` of each component's
amplitude (:func:`interpolation_error_bound`, 1.3e-15 at ``COARSE_PHASE``). Measured
against the direct sum of cosines: a few 1e-15 of the realisation's RMS
(tests/unit/test_wave_ahead.py holds it to the wave FMU's contract, 1e-12 of the RMS).
Other signals (chirp, sine, step, none) are :func:`gyrostab.wave.realisation.tau_wave` on the
grid, chunk by chunk.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import scipy.fft

from .realisation import WaveParams, realisation, tau_wave

__all__ = ["AHEAD_CHUNK", "COARSE_PHASE", "TAPS", "WaveAhead", "coarse_steps",
           "interpolation_error_bound"]

#: Largest phase advance [rad] of the highest component (``omega_max``) between two coarse
#: samples; the coarse spacing is the largest multiple of the grid step within it (20 steps
#: of 1 ms at 2 Hz, :func:`coarse_steps`).
COARSE_PHASE = 0.26
#: Coarse samples per interpolated value (Lagrange degree TAPS - 1; even).
TAPS = 16
#: Half-width of the Gaussian spreading [fine-grid points of the FFT].
SPREAD = 13
#: FFT grid points per coarse sample.
OVERSAMPLING = 3
#: Coarse samples per chunk of the polyphase product (AHEAD_CHUNK * m grid samples).
AHEAD_CHUNK = 200


def coarse_steps(p: WaveParams, h: float) -> int:
    """Grid steps ``m`` per coarse sample: ``omega_max m h <= COARSE_PHASE`` (at least 1)."""
    return max(1, int(COARSE_PHASE / (p.omega_max * h)))


@functools.lru_cache(maxsize=8)
def _lagrange_matrix(m: int, taps: int) -> np.ndarray:
    """``L[l, j]``: weight of coarse sample ``n - taps/2 + 1 + l`` for the grid sample at
    ``n + j/m`` (Lagrange basis polynomials of the nodes ``-taps/2 + 1 ... taps/2``)."""
    nodes = np.arange(taps) - (taps // 2 - 1)
    x = np.arange(m) / m
    weights = np.ones((taps, m))
    for l_index, node in enumerate(nodes):
        for other in nodes:
            if other != node:
                weights[l_index] *= (x - other) / (node - other)
    weights.setflags(write=False)
    return weights


def interpolation_error_bound(theta: float, taps: int = TAPS) -> float:
    """Largest relative error of the Lagrange interpolation of ``cos(theta n + psi)``.

    ``theta`` [rad per coarse sample] is the component's frequency times the coarse spacing;
    the bound is ``max_x |prod_j (x - j)| theta^taps / taps!`` over the middle interval.
    """
    nodes = np.arange(taps) - (taps // 2 - 1)
    x = np.linspace(0.0, 1.0, 1001)
    nodal = float(np.max(np.abs(np.prod(x[:, None] - nodes[None, :], axis=1))))
    return nodal * theta**taps / math.factorial(taps)



def _coarse_samples(p: WaveParams, spacing: float, first: int, count: int) -> np.ndarray:
    """``Re sum_i c_i exp(i w_i s_n)`` at ``s_n = (first + n) spacing - start_time``,
    ``n = 0 ... count - 1``, by the type-1 nonuniform FFT of the module docstring."""
    rel = realisation(p)
    omega = np.asarray(rel.frequencies, dtype=float)
    s_first = first * spacing - p.start_time
    # centred modes n' = n - centre, |n'| <= modes / 2
    centre = count // 2
    modes = 2 * max(centre, count - centre)
    size = scipy.fft.next_fast_len(OVERSAMPLING * modes)
    ratio = size / modes  # >= OVERSAMPLING
    tau = math.pi * SPREAD / (modes * modes * ratio * (ratio - 0.5))
    x = np.mod(omega * spacing, 2.0 * math.pi)  # phase advance per coarse sample [rad]
    coefficient = rel.amplitudes * np.exp(1j * (np.asarray(rel.phases) + omega * s_first
                                                + centre * x))
    cell = 2.0 * math.pi / size
    nearest = np.floor(x / cell).astype(np.int64)
    offsets = np.arange(-SPREAD + 1, SPREAD + 1)
    points = nearest[:, None] + offsets[None, :]
    distance = x[:, None] - cell * points
    weights = np.exp(-distance * distance / (4.0 * tau))
    spread = coefficient[:, None] * weights
    index = np.mod(points, size).ravel()
    real = np.bincount(index, weights=spread.real.ravel(), minlength=size)
    imag = np.bincount(index, weights=spread.imag.ravel(), minlength=size)
    # Re(ifft(grid)) is the inverse real FFT of grid's Hermitian part (half the work)
    half = size // 2 + 1
    mirror = np.mod(-np.arange(half), size)
    hermitian = 0.5 * ((real[:half] + real[mirror]) + 1j * (imag[:half] - imag[mirror]))
    transform = scipy.fft.irfft(hermitian, n=size)
    return transform[_mode_index(count, size)] * _deconvolution(count, size, tau)


@functools.lru_cache(maxsize=8)
def _mode_index(count: int, size: int) -> np.ndarray:
    """FFT index of the centred modes ``n - count // 2``, n = 0 ... count - 1."""
    return np.mod(np.arange(count) - count // 2, size)


@functools.lru_cache(maxsize=8)
def _deconvolution(count: int, size: int, tau: float) -> np.ndarray:
    """``1 / G_n'`` of the centred modes: the Gaussian's Fourier coefficients inverted."""
    n_prime = (np.arange(count) - count // 2).astype(float)
    values = 1.0 / (math.sqrt(tau / math.pi) * np.exp(-tau * n_prime * n_prime))
    values.setflags(write=False)
    return values


class WaveAhead:
    """``tau_wave(k h)`` [N.m] for ``k = 0 ... n_samples - 1``, made ahead in chunks.

    ``block(start, stop)`` returns the samples ``k = start ... stop - 1`` as a new array;
    chunks of ``AHEAD_CHUNK * m`` samples (:func:`coarse_steps`) are made once and the last one
    is kept,
    so a caller stepping through the run makes each chunk once. The values of a sample do not
    depend on which blocks were asked for before (same products, same shapes).

    Parameters
    ----------
    p : WaveParams
    h : float
        Grid step [s], > 0.
    n_samples : int
        Samples of the run (grid points ``0 ... n_samples - 1``).
    """

    __slots__ = ("p", "h", "n_samples", "m", "_lagrange", "_windows", "_chunk")

    def __init__(self, p: WaveParams, h: float, n_samples: int) -> None:
        self.p = p
        self.h = float(h)
        self.n_samples = int(n_samples)
        self.m = coarse_steps(p, self.h)
        self._lagrange = _lagrange_matrix(self.m, TAPS)
        self._windows: np.ndarray | None = None  # rows: the TAPS coarse samples of a point
        if p.signal == "spectrum" and p.gain != 0.0 and self.n_samples > 0:
            n_chunks = -(-self.n_samples // (AHEAD_CHUNK * self.m))
            first = -(TAPS // 2 - 1)  # TAPS/2 - 1 coarse samples before k = 0
            coarse = _coarse_samples(p, self.m * self.h, first,
                                     n_chunks * AHEAD_CHUNK + TAPS - 1)
            self._windows = np.lib.stride_tricks.sliding_window_view(coarse, TAPS)
        self._chunk: tuple[int, np.ndarray] = (-1, np.empty(0))

    def _made(self, chunk: int) -> np.ndarray:
        """The samples of chunk ``chunk`` (``AHEAD_CHUNK * m`` of them)."""
        if self._chunk[0] == chunk:
            return self._chunk[1]
        size = AHEAD_CHUNK * self.m
        start = chunk * size
        if self._windows is None:
            values = np.asarray(tau_wave((start + np.arange(size)) * self.h, self.p),
                                dtype=float)
        else:
            windows = self._windows[chunk * AHEAD_CHUNK:(chunk + 1) * AHEAD_CHUNK]
            values = (windows @ self._lagrange).ravel()
            s = (start + np.arange(size)) * self.h - self.p.start_time
            values = np.where(s >= 0.0, values, 0.0)
        self._chunk = (chunk, values)
        return values

    def block(self, start: int, stop: int) -> np.ndarray:
        """``tau_wave(k h)``, ``k = start ... stop - 1`` (within ``0 ... n_samples``)."""
        if not 0 <= start <= stop <= self.n_samples:
            raise ValueError(f"wave: block {start}..{stop} outside 0..{self.n_samples}")
        size = AHEAD_CHUNK * self.m
        parts = []
        k = start
        while k < stop:
            chunk, offset = divmod(k, size)
            end = min(stop - k, size - offset)
            parts.append(self._made(chunk)[offset:offset + end])
            k += end
        return np.concatenate(parts) if parts else np.empty(0)
