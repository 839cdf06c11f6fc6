"""gyrostab.block.last_made: the one cache of the blocks' made-once objects, bounded."""

from __future__ import annotations

import gc
import weakref

import pytest

from gyrostab.block import last_made


class _Record:
    """A stand-in for a parameter record (compared by identity, like the blocks' records)."""


def test_the_last_record_is_served_by_identity_and_its_args_by_equality():
    made: list[tuple] = []

    def factory(p, h):
        made.append((p, h))
        return object()

    cached = last_made(factory)
    a, b = _Record(), _Record()
    first = cached(a, 1e-3)
    assert cached(a, 1e-3) is first and cached(a, 0.001) is first  # equal args: same value
    assert cached(a, 2e-3) is not first  # other args: made anew
    assert cached(b, 2e-3) is not cached(a, 2e-3)  # another record: made anew
    assert len(made) == 4


def test_a_cache_of_several_holds_at_most_its_size_and_drops_the_oldest():
    calls: list[object] = []

    def factory(p):
        calls.append(p)
        return len(calls)

    cached = last_made(factory, size=3)
    records = [_Record() for _ in range(5)]
    for r in records[:3]:
        cached(r)
    assert [cached(r) for r in records[:3]] == [1, 2, 3]  # all three served, none remade
    cached(records[3])  # a fourth: the first one made is dropped
    assert cached(records[1]) == 2 and cached(records[2]) == 3 and cached(records[3]) == 4
    assert cached(records[0]) == 5  # made again
    assert len(calls) == 5


def test_a_dropped_record_is_released():
    cached = last_made(lambda p: 0.0, size=2)
    first = _Record()
    ref = weakref.ref(first)
    cached(first)
    cached(_Record())
    cached(_Record())  # pushes `first` out of the two entries
    del first
    gc.collect()
    assert ref() is None  # bounded memory: the cache held it only while it was an entry


def test_the_wrapper_keeps_the_factorys_name_and_docstring():
    def law(p):
        """The law of p."""
        return p

    assert last_made(law).__doc__ == "The law of p." and last_made(law).__name__ == "law"
    with pytest.raises(ValueError, match="size"):
        last_made(law, size=0)
