"""What the build makes and from where: paths, the six FMUs, the experiment's time settings."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

__all__ = ["ROOT", "FMU_DIR", "FMUS", "BASE_STEP", "START_TIME", "STOP_TIME", "slave_class"]

#: Repository root (holds ``build_fmus.py``, ``pyproject.toml``, ``fmus/``, ``src/``).
ROOT = Path(__file__).resolve().parents[2]
FMU_DIR = ROOT / "fmus"

#: FMU model names in signal-flow order, with their block (= SSP instance) names.
FMUS: tuple[tuple[str, str], ...] = (
    ("Wave", "wave"),
    ("Ship", "ship"),
    ("Gyro", "gyro"),
    ("Motor", "motor"),
    ("Sensor", "sensor"),
    ("Controller", "controller"),
)

BASE_STEP = 0.001  # [s] co-simulation base step (osp:FixedStepAlgorithm, DefaultExperiment)
START_TIME = 0.0  # [s]
STOP_TIME = 180.0  # [s] the thesis's test length


def slave_class(name: str) -> type:
    """The adapter class ``fmus/<name>.py:<name>`` (``"Ship"``), imported from :data:`FMU_DIR`."""
    if str(FMU_DIR) not in sys.path:
        sys.path.insert(0, str(FMU_DIR))
    return getattr(importlib.import_module(name), name)
