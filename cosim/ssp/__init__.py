"""The system description: reading SSP 1.0 files into a validated system model, and writing them.

:mod:`~cosim.ssp.reader` (``load_system``: SSP archive, directory or SSD; SSV parameter sets),
:mod:`~cosim.ssp.system` (the system model and its validation), :mod:`~cosim.ssp.archive`
(size-checked unpacking), :mod:`~cosim.ssp.parameter_values` (SSV values converted once),
:mod:`~cosim.ssp.export` (OSP / Ecos / libcosim files of a system).
"""

from .reader import load_system
from .system import Component, Connection, System, SystemValidationError, Variable

__all__ = ["Component", "Connection", "System", "SystemValidationError", "Variable", "load_system"]
