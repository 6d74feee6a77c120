"""A set of frame indices stored as sorted inclusive intervals.

A track is seen in runs of consecutive frames, so its seen frames compress to
a handful of intervals: memory grows with the number of times it re-enters
the view, not with the number of frames it is seen in (a Python ``set`` of
ints costs ~50 bytes per frame per track, the largest per-frame growth of a
long run's tracker).
"""

from __future__ import annotations

from bisect import bisect_right
from typing import Iterable, Iterator

import numpy as np


class FrameSet:
    """Frame indices as disjoint, non-adjacent intervals ``[lo_i, hi_i]``,
    increasing. Adding frames in increasing order is O(1)."""

    __slots__ = ("_lo", "_hi", "_n")

    def __init__(self, frames: Iterable[int] = ()) -> None:
        self._lo: list[int] = []
        self._hi: list[int] = []
        self._n = 0
        for f in sorted({int(f) for f in frames}):
            self.add(f)

    def add(self, frame: int) -> None:
        f = int(frame)
        if not self._lo or f > self._hi[-1] + 1:
            self._lo.append(f)
            self._hi.append(f)
        elif f == self._hi[-1] + 1:
            self._hi[-1] = f
        elif f in self:
            return
        else:
            self._set_intervals(self._lo + [f], self._hi + [f])
            return
        self._n += 1

    def __contains__(self, frame: object) -> bool:
        f = int(frame)  # type: ignore[call-overload]
        i = bisect_right(self._lo, f) - 1
        return i >= 0 and f <= self._hi[i]

    def __len__(self) -> int:
        return self._n

    def __iter__(self) -> Iterator[int]:
        for lo, hi in zip(self._lo, self._hi):
            yield from range(lo, hi + 1)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, FrameSet):
            return self._lo == other._lo and self._hi == other._hi
        if isinstance(other, (set, frozenset)):
            return len(other) == self._n and all(f in self for f in other)
        return NotImplemented

    def __repr__(self) -> str:
        return "FrameSet(" + ", ".join(f"{a}-{b}" if a != b else f"{a}" for a, b in zip(self._lo, self._hi)) + ")"

    def intervals(self) -> np.ndarray:
        """(k, 2) inclusive intervals."""
        return np.array([self._lo, self._hi], dtype=np.int64).T.reshape(-1, 2)

    def __ior__(self, other: Iterable[int]) -> "FrameSet":
        o = other if isinstance(other, FrameSet) else FrameSet(other)
        self._set_intervals(self._lo + o._lo, self._hi + o._hi)
        return self

    def _set_intervals(self, lo: list[int], hi: list[int]) -> None:
        """Sort and join (overlapping or adjacent) intervals."""
        if not lo:
            return
        order = np.lexsort((np.asarray(hi), np.asarray(lo)))
        L, H = np.asarray(lo, dtype=np.int64)[order], np.asarray(hi, dtype=np.int64)[order]
        reach = np.maximum.accumulate(H)
        start = np.ones(len(L), dtype=bool)
        start[1:] = L[1:] > reach[:-1] + 1
        idx = np.flatnonzero(start)
        self._lo = L[idx].tolist()
        self._hi = np.maximum.reduceat(H, idx).tolist()
        self._n = int(sum(h - l + 1 for l, h in zip(self._lo, self._hi)))  # noqa: E741

    def isdisjoint(self, other: Iterable[int]) -> bool:
        o = other if isinstance(other, FrameSet) else FrameSet(other)
        if not self._lo or not o._lo:
            return True
        lo, hi = np.asarray(self._lo), np.asarray(self._hi)
        # for each of o's intervals, our last one starting at or before its end
        i = np.searchsorted(lo, np.asarray(o._hi), side="right") - 1
        ok = i >= 0
        return not bool(np.any(hi[i[ok]] >= np.asarray(o._lo)[ok]))
