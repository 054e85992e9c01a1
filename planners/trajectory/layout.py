"""Where each variable and constraint row of the horizon NLP lives, by name.

Decision vector in stage order (FATROP's): [X_0, U_0, X_1, U_1, …, X_M], X_k the stage state
(x, y, ψ, φ, A, u⁻) — A the not-yet-arrived indicator, u⁻ the previous command (for the rate
penalty) — and U_k the roll command φ_cmd held over interval k. Constraint rows per stage k < M:
the dynamics (one per state), the zone slots, the area rows; the last stage has no dynamics rows
but the room-to-turn rows after its zone and area rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

STATE: tuple[str, ...] = ("x", "y", "psi", "phi", "not_arrived", "u_prev")
"""The stage state's entries, in order."""
AREA_ROWS = 4
"""Area rows per stage (x_min, x_max, y_min, y_max: eq. 49)."""
TURN_ROWS = 4
"""Room-to-turn rows of the last stage (one per edge)."""


@dataclass(frozen=True)
class StageLayout:
    """The decision vector and constraint rows of an NLP of M intervals and ``zone_slots``
    zone rows per stage."""

    M: int
    zone_slots: int
    NX: ClassVar[int] = len(STATE)
    BLOCK: ClassVar[int] = len(STATE) + 1

    @property
    def size(self) -> int:
        return self.BLOCK * self.M + self.NX

    def at(self, k: int, name: str) -> int:
        """Index of stage k's state entry ``name`` (or ``u``, its command) in the vector."""
        off = self.NX if name == "u" else STATE.index(name)
        return self.BLOCK * k + off

    def column(self, name: str) -> NDArray[np.int64]:
        """Indices of ``name`` at every stage that has it (M + 1 states, M commands)."""
        n = self.M if name == "u" else self.M + 1
        return np.array([self.at(k, name) for k in range(n)], dtype=np.int64)

    def states(self, z: Array) -> Array:
        """The lateral states [x, y, ψ, φ] at the M + 1 nodes."""
        return np.stack([z[self.column(n)] for n in STATE[:4]], axis=1)

    def commands(self, z: Array) -> Array:
        return np.asarray(z[self.column("u")])

    def pack(self, states: Array, commands: Array, u_prev: float = 0.0) -> Array:
        """The vector of states [x, y, ψ, φ] and commands, not yet arrived, u⁻ consistent."""
        z = np.zeros(self.size)
        for i, n in enumerate(STATE[:4]):
            z[self.column(n)] = states[:, i]
        z[self.column("not_arrived")] = 1.0
        z[self.column("u_prev")] = np.concatenate([[u_prev], commands])
        z[self.column("u")] = commands
        return z

    @property
    def rows_per_stage(self) -> int:
        """Constraint rows of a stage k < M (the last has no dynamics rows, and the turn rows)."""
        return self.NX + self.zone_slots + AREA_ROWS

    def zone_rows(self, k: int) -> NDArray[np.int64]:
        """The rows of stage k's zone slots."""
        first = self.rows_per_stage * k + (self.NX if k < self.M else 0)
        return np.arange(first, first + self.zone_slots, dtype=np.int64)

    def shift(self, arr: Array, k: int, block: int) -> Array:
        """Stage-ordered data (M blocks of ``block`` entries, then the last stage's) shifted by
        k blocks, the last block repeated."""
        if k <= 0:
            return arr
        head = arr[: block * self.M].reshape(self.M, block)
        tail = arr[block * self.M:]
        head = np.concatenate([head[k:], np.repeat(head[-1:], min(k, self.M), axis=0)])
        return np.concatenate([head.ravel(), tail])


__all__ = ["AREA_ROWS", "STATE", "TURN_ROWS", "StageLayout"]
