"""Fixtures of the unit tests."""

from __future__ import annotations

import math

import numpy as np
import pytest


@pytest.fixture(scope="session")
def libm_numpy() -> bool:
    """Whether numpy's float64 sin and cos are the C library's on this machine (then the
    blocks' laws over runs and their float laws agree bit for bit; numpy may use its own
    SIMD versions elsewhere, within an ulp)."""
    x = np.random.default_rng(0).uniform(-4.0, 4.0, 2000)
    return bool(np.array_equal(np.sin(x), [math.sin(v) for v in x])
                and np.array_equal(np.cos(x), [math.cos(v) for v in x]))
