"""The console's window of the newest ring records (for plots and the WebSocket)."""

from __future__ import annotations

import threading

import numpy as np

from backend.telemetry import SAMPLE_DTYPE

__all__ = ["History"]


class History:
    """The newest ``capacity`` ring records (for plots and the WebSocket)."""

    def __init__(self, capacity: int, dtype: np.dtype = SAMPLE_DTYPE) -> None:
        self.buf = np.zeros(capacity, dtype=dtype)
        self.n = 0
        self.lock = threading.Lock()

    def extend(self, recs: np.ndarray) -> None:
        cap = len(self.buf)
        if len(recs) >= cap:
            recs = recs[-cap:]
        with self.lock:
            i = self.n % cap
            k = len(recs)
            first = min(k, cap - i)
            self.buf[i : i + first] = recs[:first]
            if k > first:
                self.buf[: k - first] = recs[first:]
            self.n += k

    def last(self, k: int) -> np.ndarray:
        cap = len(self.buf)
        with self.lock:
            k = min(k, self.n, cap)
            if k <= 0:
                return self.buf[:0].copy()
            end = self.n % cap
            if end >= k:
                return self.buf[end - k : end].copy()
            return np.concatenate((self.buf[cap - (k - end) :], self.buf[:end]))

    def since(self, count: int) -> tuple[np.ndarray, int]:
        """Records after the ``count``-th one (at most the capacity), and the new count."""
        with self.lock:
            n = self.n
        return self.last(n - count), n

