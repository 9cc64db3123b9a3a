"""The in-memory history of one run: per-episode arrays, preallocated to the budget, filled in episode order.

One row per episode: the parameters, every outcome field the environment reports, the context fields (when the
context varies; environments report them with the outcome) and the context's encoding, the outcome's encoding in
the goal space, the goal targeted, the phase and the module. The layout depends only on the environment's declared
fields (``imgep.contract``), never on a particular simulator; ``imgep.formats.run`` writes and reads it.

The history is the run's only archive: the nearest-neighbour policy reads its parameters and its ``keys`` in place.
The keys are the context encoding and then the outcome encoding of each episode, stored dimension-major (one row
per dimension: the search's layout); ``context_encoding`` and ``encoding`` are (capacity, ·) views of them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from imgep.contract import Field, Outcome


class History:
    """Arrays for a run of ``capacity`` episodes; memory does not grow as it runs."""

    def __init__(
        self,
        capacity: int,
        n_params: int,
        goal_dim: int,
        *,
        outcome_fields: Sequence[Field],
        phases: Sequence[str],
        context_fields: Sequence[Field] = (),
        context_dim: int = 0,
    ) -> None:
        self.outcome_fields, self.context_fields, self.phases = (
            tuple(outcome_fields),
            tuple(context_fields),
            tuple(phases),
        )
        self.params = np.empty((capacity, n_params))
        self.outcomes = {f.name: np.empty((capacity, *f.shape), dtype=f.dtype) for f in self.outcome_fields}
        self.contexts = {f.name: np.empty((capacity, *f.shape), dtype=f.dtype) for f in self.context_fields}
        self.keys = np.full((context_dim + goal_dim, capacity), np.nan)  # (C + G, capacity)
        self.context_encoding = self.keys[:context_dim].T if context_dim else None  # (capacity, C) view
        self.encoding = self.keys[context_dim:].T  # (capacity, G) view
        self.goal = np.full((capacity, goal_dim), np.nan)
        self.phase = np.empty(capacity, dtype=np.uint8)
        self.module = np.full(capacity, -1, dtype=np.int16)
        self.size = 0
        self._columns = {**self.outcomes, **self.contexts}  # what record copies from an outcome
        self._phase_codes = {name: i for i, name in enumerate(self.phases)}

    def record(
        self,
        params: np.ndarray,
        outcome: Outcome,
        encoding: np.ndarray | None,
        *,
        phase: str,
        goal: np.ndarray | None = None,
        dims: tuple[int, ...] = (),
        module: int = -1,
        context_code: np.ndarray | None = None,
    ) -> slice:
        """Append k episodes (their outcome and context fields); ``goal`` (d,) lands in columns ``dims``; the
        context encoding (C,) applies to all k."""
        rows = slice(self.size, self.size + len(params))
        if rows.stop > len(self.params):
            raise ValueError(f"history: {rows.stop} episodes exceed its capacity of {len(self.params)}")
        code = self._phase_codes.get(phase)
        if code is None:
            raise ValueError(f"history: unknown phase {phase!r}; its phases are {', '.join(self.phases)}")
        self.params[rows] = params
        arrays = outcome.arrays
        for name, column in self._columns.items():
            column[rows] = arrays[name]
        if context_code is not None:
            self.context_encoding[rows] = context_code
        if encoding is not None:
            self.encoding[rows] = encoding
        if goal is not None:
            self.goal[rows, list(dims)] = goal
        self.phase[rows] = code
        self.module[rows] = module
        self.size = rows.stop
        return rows

    def outcome(self, rows: slice | np.ndarray, *, copy: bool = True) -> Outcome:
        """The outcomes recorded in ``rows`` (copies, or views of the history for a reader that only reads)."""
        if copy:
            return Outcome({name: column[rows].copy() for name, column in self.outcomes.items()})
        return Outcome({name: column[rows] for name, column in self.outcomes.items()})

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded episodes, one array per column, all of length ``size``, in the file's order: views of the
        history, except the encodings, which come as row-major copies (the layout every other column has)."""
        n = self.size
        out = {"params": self.params[:n], **{k: v[:n] for k, v in self.outcomes.items()}}
        out.update({k: v[:n] for k, v in self.contexts.items()})
        if self.context_encoding is not None:
            out["context_encoding"] = np.ascontiguousarray(self.context_encoding[:n])
        out.update(encoding=np.ascontiguousarray(self.encoding[:n]), goal=self.goal[:n], phase=self.phase[:n],
                   module=self.module[:n])  # fmt: skip
        return out
