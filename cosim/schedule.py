"""Multi-rate schedule and stepping order of the fixed-step algorithms.

Time is an integer step count: the communication points are ``t_n = t0 + n·h`` computed from
``n`` (never accumulated), with ``h`` the base step.

A slave with step-size hint ``k·h`` steps only at base steps ``n`` with ``n % k == 0``, with
step size ``k·h``, from ``t_n``. Output visibility of such a slave follows libcosim by
default (``visibility="end"``): its new outputs are read at the end of the base step in which
its macro step ends, i.e. consumers see them from ``t_n+k`` on. ``visibility="start"`` gives
ecos' behaviour: the outputs (values at ``t_n+k``) are read right after the slave stepped and
are visible from ``t_n+1`` on, i.e. ahead of time. :func:`gauss_seidel_order` orders the
slaves for Gauss-Seidel from the connection graph.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from .ssp.system import Component, Connection

__all__ = ["decimation_factors", "Schedule", "gauss_seidel_order"]


def decimation_factors(
    base_step: float, hints: Mapping[str, float | None], rtol: float = 1e-9
) -> dict[str, int]:
    """Integer decimation factor of each slave from its step-size hint.

    Parameters
    ----------
    base_step : float
        Base communication step ``h`` [s].
    hints : mapping instance -> hint [s] or None
        ``None`` means "every base step" (factor 1).
    rtol : float
        Relative tolerance of the multiple check (hints are decimal literals such as
        ``0.01`` over ``h = 0.001``, which are not exact binary multiples).

    Raises
    ------
    ValueError
        Naming every instance whose hint is not a positive integer multiple of ``h``.
    """
    out: dict[str, int] = {}
    bad = []
    for name, hint in hints.items():
        if hint is None:
            out[name] = 1
            continue
        ratio = hint / base_step
        k = round(ratio)
        if k < 1 or abs(ratio - k) > rtol * max(1.0, ratio):
            bad.append(f"{name}: step size hint {hint:g} s is not an integer multiple of the "
                       f"base step {base_step:g} s")
        else:
            out[name] = int(k)
    if bad:
        raise ValueError("invalid step size hints:\n  " + "\n  ".join(bad))
    return out


class Schedule:
    """Which slaves step and which are read at each base step (period = lcm of factors).

    Parameters
    ----------
    factors : sequence of int
        Decimation factor of each slave (system order).
    visibility : {"end", "start"}
        When a decimated slave's outputs are read (see module docstring).
    """

    _MAX_TABLE = 4096

    def __init__(self, factors: Sequence[int], visibility: str = "end") -> None:
        if visibility not in ("end", "start"):
            raise ValueError(f"visibility must be 'end' (libcosim) or 'start' (ecos), "
                             f"not {visibility!r}")
        self.factors = [int(k) for k in factors]
        self.visibility = visibility
        self.period = math.lcm(*self.factors) if self.factors else 1
        self.uniform = all(k == 1 for k in self.factors)
        self._table = None
        if self.period <= self._MAX_TABLE:
            self._table = [self._compute(p) for p in range(self.period)]

    def _compute(self, n: int) -> tuple[list[int], list[int]]:
        stepping = [i for i, k in enumerate(self.factors) if n % k == 0]
        if self.visibility == "start":
            reading = stepping
        else:
            reading = [i for i, k in enumerate(self.factors) if (n + 1) % k == 0]
        return stepping, reading

    def at(self, n: int) -> tuple[list[int], list[int]]:
        """``(stepping, reading)`` slave indices at base step ``n``."""
        if self._table is not None:
            return self._table[n % self.period]
        return self._compute(n)


def gauss_seidel_order(
    components: Sequence[Component], connections: Sequence[Connection]
) -> list[str]:
    """Deterministic Gauss-Seidel stepping order from the connection graph.

    The graph has an edge ``a → b`` for every connection from ``a`` to ``b``. An edge is
    *strong* when some *connected* output of ``b`` depends directly on the connected input
    (from ``ModelStructure``; unknown dependencies count as strong), *weak* otherwise.

    Kahn's topological sort; ties are broken by the order of declaration in the system. When
    every remaining component has an incoming edge (a cycle), the one with the fewest strong
    incoming edges from the remaining components is taken next (then fewest edges, then
    declaration order): cycles are cut preferably where the consumer has no direct
    feed-through, so the cut costs one step of delay on a state-like input only.

    Returns
    -------
    list of str
        Instance names in stepping order.
    """
    names = [c.name for c in components]
    comp_by = {c.name: c for c in components}
    incoming: dict[str, list[tuple[str, bool]]] = {n: [] for n in names}
    used: dict[str, set[str]] = {}  # outputs of each component that feed a connection
    for c in connections:
        used.setdefault(c.start_element, set()).add(c.start_connector)
    for c in connections:
        if c.start_element == c.end_element:
            continue
        consumer = comp_by[c.end_element]
        outputs = sorted(used.get(c.end_element, ()))
        strong = any(consumer.depends(o, c.end_connector) for o in outputs)
        incoming[c.end_element].append((c.start_element, strong))
    remaining = list(names)
    order: list[str] = []
    while remaining:
        live = set(remaining)

        def counts(n: str, live: set[str] = live) -> tuple[int, int]:
            edges = [(s, st) for s, st in incoming[n] if s in live]
            return sum(1 for _, st in edges if st), len(edges)

        ready = [n for n in remaining if counts(n)[1] == 0]
        if ready:
            pick = ready[0]
        else:
            pick = min(remaining, key=lambda n: (*counts(n), names.index(n)))
        order.append(pick)
        remaining.remove(pick)
    return order

