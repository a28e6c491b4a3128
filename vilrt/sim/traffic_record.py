"""Trajectory recorder of the virtual vehicles (id, time, position, speed, acceleration), for the
later energy and flow analysis of upstream traffic (paper section "Traffic flow effects")."""

from __future__ import annotations

from pathlib import Path

import numpy as np

RECORD_DTYPE = np.dtype([("t_s", "f8"), ("vehicle_id", "i4"), ("s_m", "f8"), ("v_mps", "f4"), ("a_mps2", "f4")])


class TrafficRecorder:
    """Append-only table with amortised O(1) growth (capacity doubles; no per-row objects)."""

    def __init__(self, initial_rows: int = 1 << 16) -> None:
        self._rows = np.empty(initial_rows, dtype=RECORD_DTYPE)
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def append(self, t_s: float, ids: np.ndarray, s_m: np.ndarray, v_mps: np.ndarray, a_mps2: np.ndarray) -> None:
        k = len(ids)
        if self._n + k > len(self._rows):
            grown = np.empty(max(2 * len(self._rows), self._n + k), dtype=RECORD_DTYPE)
            grown[: self._n] = self._rows[: self._n]
            self._rows = grown
        block = self._rows[self._n : self._n + k]
        block["t_s"] = t_s
        block["vehicle_id"] = ids
        block["s_m"] = s_m
        block["v_mps"] = v_mps
        block["a_mps2"] = a_mps2
        self._n += k

    @property
    def rows(self) -> np.ndarray:
        """A view of the recorded rows (structured array with RECORD_DTYPE)."""
        return self._rows[: self._n]

    def save(self, path: str | Path) -> None:
        """Write the table as ``.npz`` (one array per column)."""
        rows = self.rows
        np.savez_compressed(path, **{name: rows[name] for name in RECORD_DTYPE.names})
