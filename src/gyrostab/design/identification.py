"""System identification as in thesis Tables 5.1 / 5.2 (MATLAB ``tfest`` + ``compare``).

:func:`fit_second_order` identifies 1 / (a s² + b s + c) from a torque -> roll response,
:func:`fit_first_order` 1 / (tau s + k) from a command -> response record, both by
output-error least squares on a simulation from rest; :func:`fit_percent` is MATLAB's NRMSE
fit-to-data [%]. Errors name the block ``"analysis"`` and the offending array.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import control as ct
import numpy as np
import scipy.optimize
import scipy.signal

from ..errors import InputError, ParameterError

__all__ = ["FitResult", "fit_percent", "fit_second_order", "fit_first_order"]

_BLOCK = "analysis"


@dataclasses.dataclass(frozen=True)
class FitResult:
    """An identified all-pole transfer function 1 / (den[0] sⁿ + ... + den[n]).

    Attributes
    ----------
    den : ndarray
        Denominator coefficients, highest power first (``[a, b, c]`` for 1/(a s² + b s + c),
        ``[tau, k]`` for 1/(tau s + k)).
    fit_percent : float
        NRMSE fit to the data [%], :func:`fit_percent` (MATLAB ``compare``).
    natural_frequency : float or None
        √(c/a) [rad/s] for a second-order fit (Table 5.1's column).
    damping_ratio : float or None
        b / (2√(a c)) for a second-order fit.
    cost : float
        Final sum of squared output errors.
    """

    den: np.ndarray
    fit_percent: float
    natural_frequency: float | None
    damping_ratio: float | None
    cost: float

    @property
    def transfer_function(self) -> ct.TransferFunction:
        """The fitted model as ``control.TransferFunction``."""
        return ct.tf([1.0], list(self.den))


def fit_percent(measured: np.ndarray, simulated: np.ndarray) -> float:
    """Normalised-RMSE fit [%] = 100·(1 − ‖y − ŷ‖ / ‖y − mean(y)‖) (MATLAB ``compare``).

    100 % is a perfect fit; 0 % is no better than the mean; it can be negative.
    """
    y = np.asarray(measured, dtype=float)
    yh = np.asarray(simulated, dtype=float)
    denom = float(np.linalg.norm(y - y.mean()))
    if denom == 0.0:
        raise InputError(_BLOCK, "measured", 0.0, 0.0)
    return 100.0 * (1.0 - float(np.linalg.norm(y - yh)) / denom)


def _check_signals(t: np.ndarray, u: np.ndarray, y: np.ndarray) -> float:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 10 or u.shape != t.shape or y.shape != t.shape:
        raise ParameterError(
            _BLOCK, "t", t.shape, "t, input and output must be 1-D arrays of equal length >= 10"
        )
    for name, arr in (("t", t), ("input", u), ("output", y)):
        bad = ~np.isfinite(arr)
        if bad.any():
            k = int(np.argmax(bad))
            raise InputError(_BLOCK, name, float(arr[k]), float(t[k]) if name != "t" else 0.0)
    dt = np.diff(t)
    h = float(np.mean(dt))
    if not h > 0 or np.max(np.abs(dt - h)) > 1e-6 * h:
        raise ParameterError(_BLOCK, "t", h, "samples must be uniformly spaced and increasing")
    return h


def _simulate_all_pole(den: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """Response of 1/den(s) to ``u`` from rest (x(0) = 0), input linearly interpolated.

    ``lfilter`` of the FOH discretisation assumes the input was 0 before the first sample,
    so the constant part u[0] is split off and applied through the ZOH discretisation (exact
    for a constant input): y = FOH(u − u[0]) + u[0]·ZOH(1).
    """
    n = len(den) - 1
    num = np.zeros(n + 1)
    num[-1] = 1.0
    with warnings.catch_warnings():
        # cont2discrete normalises a numerator with leading zeros and warns about it.
        warnings.simplefilter("ignore", scipy.signal.BadCoefficients)
        bf, af, _ = scipy.signal.cont2discrete((num, den), h, method="foh")
        bz, az, _ = scipy.signal.cont2discrete((num, den), h, method="zoh")
    u0 = float(u[0])
    y = scipy.signal.lfilter(np.ravel(bf), np.ravel(af), u - u0)
    if u0 != 0.0:
        y = y + u0 * scipy.signal.lfilter(np.ravel(bz), np.ravel(az), np.ones_like(u))
    return y


def _fit_all_pole(t: np.ndarray, u: np.ndarray, y: np.ndarray, order: int) -> FitResult:
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    h = _check_signals(t, u, y)
    # 1) equation-error least squares: sum_k den_k y^(n-k) = u, derivatives by central
    #    differences (initial guess only).
    derivs = [y]
    for _ in range(order):
        derivs.append(np.gradient(derivs[-1], h))
    regress = np.column_stack([derivs[order - k] for k in range(order + 1)])
    trim = slice(order + 1, -(order + 1))
    den0, *_ = np.linalg.lstsq(regress[trim], u[trim], rcond=None)
    scale = np.where(np.abs(den0) > 0, np.abs(den0), 1.0)
    den0 = np.maximum(den0, 1e-6 * scale)

    # 2) output-error refinement (what tfest/compare measure): simulate from rest.
    def residual(z: np.ndarray) -> np.ndarray:
        return _simulate_all_pole(z * scale, u, h) - y

    sol = scipy.optimize.least_squares(
        residual,
        den0 / scale,
        bounds=(np.zeros(order + 1), np.full(order + 1, np.inf)),
        x_scale="jac",
        xtol=1e-14,
        ftol=1e-14,
        gtol=1e-14,
        max_nfev=400,
    )
    den = sol.x * scale
    yhat = _simulate_all_pole(den, u, h)
    fit = fit_percent(y, yhat)
    wn = zeta = None
    if order == 2 and den[0] > 0 and den[2] > 0:
        wn = float(math.sqrt(den[2] / den[0]))
        zeta = float(den[1] / (2.0 * math.sqrt(den[0] * den[2])))
    return FitResult(den=den, fit_percent=fit, natural_frequency=wn, damping_ratio=zeta,
                     cost=float(2.0 * sol.cost))


def fit_second_order(t: np.ndarray, torque: np.ndarray, roll: np.ndarray) -> FitResult:
    """Fit φ/τ = 1/(a s² + b s + c) to a chirp response (Table 5.1).

    Parameters
    ----------
    t : ndarray
        Uniform sample times [s].
    torque : ndarray
        Applied roll torque τ [N·m] (the chirp).
    roll : ndarray
        Measured roll φ [rad], starting from rest.

    Returns
    -------
    FitResult
        ``den = [a, b, c]`` (a ≙ I44 [kg·m²], b ≙ B44 [N·m·s/rad], c ≙ C44 [N·m/rad]),
        ``natural_frequency = √(c/a)`` and the fit % (NRMSE).

    Notes
    -----
    Two stages: an equation-error least-squares guess (a φ'' + b φ' + c φ = τ with
    central-difference derivatives), then an output-error refinement with
    ``scipy.optimize.least_squares`` that simulates the model from rest with the torque
    linearly interpolated between samples (exact FOH discretisation), which is what MATLAB's
    ``tfest`` + ``compare`` do.
    """
    return _fit_all_pole(t, np.asarray(torque, float), np.asarray(roll, float), 2)


def fit_first_order(t: np.ndarray, command: np.ndarray, response: np.ndarray) -> FitResult:
    """Fit response/command = 1/(τ s + k) (Table 5.2 layout, e.g. 1/(0.013 s + 1.005)).

    As :func:`fit_second_order`, with the commanded precession rate [rad/s] for the torque and
    the measured precession rate [rad/s], from rest, for the roll. Returns ``den = [tau, k]``:
    the time constant is τ/k [s] and the DC gain 1/k.
    """
    return _fit_all_pole(t, np.asarray(command, float), np.asarray(response, float), 1)
