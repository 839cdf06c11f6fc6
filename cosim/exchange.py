"""The value exchange of an execution: the vectors every algorithm reads and writes.

:class:`Exchange` owns two vectors per base type: ``Y`` (every value read from the slaves
after a step: connection sources and observed variables) and ``U`` (every value written to the
slaves before a step: connection targets and manipulated inputs). Each slave's buffers are
views of slices of these vectors, so one ``fmi2GetReal`` fills its part of ``Y`` in place.
A connection is a precomputed pair of indices; the copy ``U[dst] = factor·Y[src] + offset``
is one numpy fancy-indexing operation per base type (the figures: docs/ARCHITECTURE.md).
Overrides (manipulators) hold an input or output at a value: an output override replaces the
value after every read of its slave, an input override replaces the delivered value.
Names are ``"instance.variable"``; ``KeyError`` for a name the exchange does not hold.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from .slave import BASE_TYPE_DTYPES, Slave
from .ssp.system import Connection

__all__ = ["BASE_TYPES", "Exchange"]

BASE_TYPES = ("Real", "Integer", "Boolean")


class Exchange:
    """Exchange vectors, connection index arrays and overrides.

    Parameters
    ----------
    slaves : sequence of Slave
        In system order; indices below refer to this order.
    connections : sequence of Connection
        Validated connections (source output → target input).
    observed : mapping instance -> iterable of variable names, optional
        Extra variables to read after every step (for observers).
    settable : mapping instance -> iterable of variable names, optional
        Extra inputs to write before every step (manipulated, unconnected inputs).
    sampled : mapping instance -> iterable of variable names, optional
        Extra variables needed only at the steps a recorder samples them (recorders with
        ``every > 1``). They are read like the observed ones (:meth:`read` reads every
        variable); in each slave's slice of ``Y`` they come last, from
        ``sampled_from[i][base_type]`` on, so the stepping core can read them at those steps
        only (:mod:`cosim.core`). A name also connected or observed is read every step.
    """

    def __init__(
        self,
        slaves: Sequence[Slave],
        connections: Sequence[Connection],
        observed: Mapping[str, Sequence[str]] | None = None,
        settable: Mapping[str, Sequence[str]] | None = None,
        sampled: Mapping[str, Sequence[str]] | None = None,
    ) -> None:
        self.slaves = list(slaves)
        self.index = {s.name: i for i, s in enumerate(self.slaves)}
        self.connections = list(connections)
        observed = observed or {}
        settable = settable or {}
        gets: list[dict[str, list[str]]] = [{k: [] for k in BASE_TYPES} for _ in slaves]
        sets: list[dict[str, list[str]]] = [{k: [] for k in BASE_TYPES} for _ in slaves]

        def add(table: list[dict[str, list[str]]], inst: str, var: str) -> None:
            i = self.index[inst]
            v = self.slaves[i].variable(var)
            if v.base_type not in BASE_TYPES:
                return
            lst = table[i][v.base_type]
            if var not in lst:
                lst.append(var)

        for c in self.connections:
            add(gets, c.start_element, c.start_connector)
            add(sets, c.end_element, c.end_connector)
        for inst, names in observed.items():
            for n in names:
                add(gets, inst, n)
        for inst, names in settable.items():
            for n in names:
                add(sets, inst, n)
        #: per slave and base type: where its sampled-only variables start in its slice
        self.sampled_from: list[dict[str, int]] = [{k: len(t[k]) for k in BASE_TYPES}
                                                   for t in gets]
        for inst, names in (sampled or {}).items():
            for n in names:
                add(gets, inst, n)

        #: ``(base_type, index)`` in ``Y`` / ``U`` of ``"instance.variable"``
        self.y_index: dict[str, tuple[str, int]] = {}
        self.u_index: dict[str, tuple[str, int]] = {}
        self.Y: dict[str, np.ndarray] = {}
        self.U: dict[str, np.ndarray] = {}
        for table, store, index in ((gets, self.Y, self.y_index), (sets, self.U, self.u_index)):
            for base_type in BASE_TYPES:
                total = sum(len(t[base_type]) for t in table)
                store[base_type] = np.zeros(total, dtype=BASE_TYPE_DTYPES[base_type])
                off = 0
                for i, t in enumerate(table):
                    for j, var in enumerate(t[base_type]):
                        index[f"{self.slaves[i].name}.{var}"] = (base_type, off + j)
                    off += len(t[base_type])
        # bind views
        for i, s in enumerate(self.slaves):
            bget: dict[str, Any] = {}
            bset: dict[str, Any] = {}
            for table, store, index, out in ((gets, self.Y, self.y_index, bget),
                                             (sets, self.U, self.u_index, bset)):
                for base_type in BASE_TYPES:
                    names = table[i][base_type]
                    if not names:
                        continue
                    first = index[f"{s.name}.{names[0]}"][1]
                    refs = np.array([s.variables[n].value_reference for n in names],
                                    dtype=np.uint32)
                    out[base_type] = (refs, store[base_type][first:first + len(names)])
            s.bind(bget, bset)
        # initial U = start values of the inputs (what the FMU holds before any set)
        for name, (base_type, j) in self.u_index.items():
            inst, _, var = name.partition(".")
            start = self.slaves[self.index[inst]].variables[var].start
            if start is not None:
                self.U[base_type][j] = start
        self._copies = self._build_copies(self.connections)
        self.copies_from = [
            self._build_copies([c for c in self.connections if c.start_element == s.name])
            for s in self.slaves
        ]
        self._u_forces: dict[tuple[str, int], float] = {}
        self._u_force_arrays: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        #: per slave: list of (the base type's array, index, value) applied after each get
        self.output_forces: list[list[tuple[np.ndarray, int, float]]] = [[] for _ in slaves]
        self._y_forces: dict[str, float] = {}

    def _build_copies(self, conns: Sequence[Connection]) -> list[tuple]:
        out: list[tuple] = []
        for base_type in BASE_TYPES:
            sel = [c for c in conns
                   if self.y_index.get(c.source, ("", 0))[0] == base_type]
            if not sel:
                continue
            src = np.array([self.y_index[c.source][1] for c in sel], dtype=np.intp)
            dst = np.array([self.u_index[c.target][1] for c in sel], dtype=np.intp)
            fac = np.array([c.factor for c in sel], dtype=np.float64)
            off = np.array([c.offset for c in sel], dtype=np.float64)
            identity = all(c.is_identity for c in sel)
            if identity and len(sel) == 1:  # a scalar assignment is ~5x cheaper than fancy
                out.append((self.Y[base_type], self.U[base_type], int(src[0]), int(dst[0]),
                            fac, off, True))
            else:
                out.append((self.Y[base_type], self.U[base_type], src, dst, fac, off, identity))
        return out

    # ------------------------------------------------------------------ copying
    def copy_all(self) -> None:
        """Deliver every connection: ``U[dst] = factor·Y[src] + offset``; then input overrides."""
        self._deliver(self._copies)

    def copy_from(self, i: int) -> None:
        """Deliver the connections leaving slave ``i`` (Gauss-Seidel); then input overrides."""
        self._deliver(self.copies_from[i])

    def _deliver(self, copies: list[tuple]) -> None:
        for Y, U, src, dst, fac, off, identity in copies:
            if identity:
                U[dst] = Y[src]
            else:
                U[dst] = Y[src] * fac + off
        if self._u_force_arrays:
            for U, idx, vals in self._u_force_arrays:
                U[idx] = vals

    def read(self, slaves: Iterable[int]) -> None:
        """Read the outputs of each slave of ``slaves`` (indices) into ``Y``; overridden
        outputs keep their override."""
        every, forces = self.slaves, self.output_forces
        for i in slaves:
            every[i].get_outputs()
            if forces[i]:
                for arr, j, value in forces[i]:
                    arr[j] = value

    # ------------------------------------------------------------------ overrides
    def force_input(self, name: str, value: float | None) -> None:
        """Hold input ``"inst.var"`` at ``value`` regardless of its connection (None = release)."""
        base_type, j = self.u_index[name]
        if value is None:
            self._u_forces.pop((base_type, j), None)
        else:
            self._u_forces[(base_type, j)] = value
            self.U[base_type][j] = value
        arrays = []
        for k in BASE_TYPES:
            items = [(j2, v) for (k2, j2), v in self._u_forces.items() if k2 == k]
            if items:
                idx = np.array([a for a, _ in items], dtype=np.intp)
                vals: np.ndarray = np.array([b for _, b in items], dtype=BASE_TYPE_DTYPES[k])
                arrays.append((self.U[k], idx, vals))
        self._u_force_arrays = arrays

    def force_output(self, name: str, value: float | None) -> None:
        """Replace output ``"inst.var"`` by ``value`` after every read (None = release).

        The override is delivered to the consumers at once, so an override made before base
        step ``n`` is the link value over ``[t_n, t_n+1]`` (as if the source had output it at
        ``t_n``). Releasing leaves the value until the source is next read.
        """
        base_type, j = self.y_index[name]
        if value is None:
            self._y_forces.pop(name, None)
        else:
            self._y_forces[name] = value
            self.Y[base_type][j] = value
        inst = name.partition(".")[0]
        i = self.index[inst]
        self.output_forces[i] = [
            (self.Y[self.y_index[n][0]], self.y_index[n][1], v)
            for n, v in self._y_forces.items() if n.partition(".")[0] == inst
        ]
        if value is not None:
            self.copy_from(i)  # consumers see the override from the current step on

    @property
    def forced(self) -> dict[str, float]:
        """Currently overridden ``"inst.var"`` names and values."""
        out = dict(self._y_forces)
        for name, (base_type, j) in self.u_index.items():
            if (base_type, j) in self._u_forces:
                out[name] = self._u_forces[(base_type, j)]
        return out

    def snapshot_u(self) -> dict[str, np.ndarray]:
        """Copies of the ``U`` vectors."""
        return {k: v.copy() for k, v in self.U.items()}

