"""Wave block: the roll excitation moment ``tau_wave`` [N.m] acting on the ship.

The block (:data:`BLOCK`, a :class:`~gyrostab.block.SourceBlock`) and every public name of its
three modules, by role:

* :mod:`gyrostab.wave.spectra`: the wave elevation spectra (thesis §2.2, PM, Bretschneider,
  ITTC, ISSC, JONSWAP), their moments and the roll moment spectrum (physics.md §3.5);
* :mod:`gyrostab.wave.realisation`: :class:`WaveParams`, the seeded realisation of eq 2.36
  and the signals ``tau_wave(t)`` (spectrum, chirp, sine, step, none);
* :mod:`gyrostab.wave.grid`: the block's grid fast path :class:`GridSynthesis`.
"""

from __future__ import annotations

from ..block import SourceBlock
from .grid import GRID_CHUNK, GridSynthesis, grid_outputs, grid_synthesis
from .realisation import (
    SIGNALS,
    SPECTRA,
    Realisation,
    WaveParams,
    elevation_spectrum,
    moment_spectrum,
    outputs,
    realisation,
    tau_wave,
)
from .spectra import (
    ISSC_PEAK_TO_MEAN,
    PM_ALPHA,
    PM_BETA,
    bretschneider,
    general_pm,
    issc,
    ittc,
    jonswap,
    jonswap_normalisation,
    mean_period,
    peak_period,
    pierson_moskowitz,
    pierson_moskowitz_hs,
    pierson_moskowitz_wind,
    roll_moment_spectrum,
    significant_height,
    spectral_moment,
    zero_crossing_period,
)

__all__ = [
    "BLOCK",
    "WaveParams",
    "SIGNALS",
    "SPECTRA",
    "PM_ALPHA",
    "PM_BETA",
    "ISSC_PEAK_TO_MEAN",
    "general_pm",
    "pierson_moskowitz",
    "bretschneider",
    "pierson_moskowitz_wind",
    "pierson_moskowitz_hs",
    "ittc",
    "issc",
    "jonswap",
    "jonswap_normalisation",
    "spectral_moment",
    "significant_height",
    "mean_period",
    "zero_crossing_period",
    "peak_period",
    "elevation_spectrum",
    "roll_moment_spectrum",
    "moment_spectrum",
    "Realisation",
    "realisation",
    "tau_wave",
    "outputs",
    "GRID_CHUNK",
    "GridSynthesis",
    "grid_synthesis",
    "grid_outputs",
]

BLOCK = SourceBlock(name="wave", params=WaveParams, output_names=("tau_wave",), outputs=outputs,
                    grid_outputs=grid_outputs)
