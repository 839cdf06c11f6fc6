"""The one wiring table: consistent with the blocks, and the table docs/ARCHITECTURE.md shows."""

from __future__ import annotations

import pathlib
import re

import pytest

import gyrostab
from gyrostab import parameters, wiring

ARCHITECTURE = pathlib.Path(__file__).resolve().parents[2] / "docs" / "ARCHITECTURE.md"


def _block(name: str):
    return gyrostab.block_descriptor(name)


def test_every_connection_joins_an_output_to_an_input():
    for start, output, end, inp in wiring.CONNECTIONS:
        assert output in _block(start).output_names, (start, output)
        assert inp in getattr(_block(end), "input_names", ()), (end, inp)


def test_every_block_input_is_fed_exactly_once():
    ends = [(end, inp) for _, _, end, inp in wiring.CONNECTIONS]
    assert len(ends) == len(set(ends))
    inputs = {
        (name, inp)
        for name in parameters.BLOCK_NAMES
        for inp in getattr(_block(name), "input_names", ())
    }
    assert set(ends) == inputs


def test_source_names_the_feeding_output_and_rejects_an_unfed_input():
    assert wiring.source("ship", "tau_gyro") == ("gyro", "tau_roll")
    with pytest.raises(KeyError, match="wave.tau_wave"):
        wiring.source("wave", "tau_wave")


def test_the_architecture_table_is_the_wiring_table():
    text = ARCHITECTURE.read_text(encoding="utf-8")
    section = text.split("## Signal flow", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `(\w+)\.(\w+)` \| `(\w+)\.(\w+)` \|$", section, flags=re.MULTILINE)
    assert tuple(rows) == wiring.CONNECTIONS
