"""Key layout of egograph's factor graph.

Paper/issue notation -> GTSAM keys (``gtsam.Symbol(chr, index)``):

=========  ===============================  ==============================
notation   meaning                          key
=========  ===============================  ==============================
X(t)       camera pose at frame t           ``Symbol(camera_symbol, t)``
L(j)       static landmark of track j,      ``Symbol(object_symbol,
           segment s (a new one after each  j << 32 | s)``
           time the object moved)
O(j,t)     pose of moving track j at t      ``Symbol(motion_symbol,
                                            j << 32 | t)`` (or the object
                                            symbol with bit 31 set when both
                                            share one symbol)
=========  ===============================  ==============================

The index of a ``gtsam.Symbol`` has 56 bits: track ids below 2**24 and frame
or segment numbers below 2**31 fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam

TRACK_SHIFT = 32
MOVING_BIT = 1 << 31
MAX_TRACK_ID = (1 << 24) - 1
MAX_SUB = MOVING_BIT - 1


@dataclass(frozen=True)
class KeyScheme:
    """Which ``gtsam.Symbol`` characters egograph uses; a SLAM system that
    hosts the object map picks symbols its own graph does not use."""

    object_symbol: str = "l"
    motion_symbol: str | None = "o"  # None: moving nodes share object_symbol (bit 31 set)
    camera_symbol: str = "x"

    def __post_init__(self) -> None:
        for s in (self.object_symbol, self.motion_symbol, self.camera_symbol):
            if s is not None and (len(s) != 1 or not s.isprintable()):
                raise ValueError(f"key symbols must be single printable characters, got {s!r}")

    def landmark(self, track_id: int, segment: int = 0) -> int:
        """Key of L(j) (static segment ``segment`` of track ``track_id``)."""
        _check(track_id, segment)
        return gtsam.Symbol(self.object_symbol, (int(track_id) << TRACK_SHIFT) | int(segment)).key()

    def moving(self, track_id: int, frame: int) -> int:
        """Key of O(j, t)."""
        _check(track_id, frame)
        if self.motion_symbol is None:
            return gtsam.Symbol(self.object_symbol, (int(track_id) << TRACK_SHIFT) | MOVING_BIT | int(frame)).key()
        return gtsam.Symbol(self.motion_symbol, (int(track_id) << TRACK_SHIFT) | int(frame)).key()

    def camera(self, frame: int) -> int:
        """Key of X(t)."""
        return gtsam.Symbol(self.camera_symbol, int(frame)).key()

    def decode(self, key: int) -> tuple[str, int, int]:
        """``(kind, a, b)``: ``("landmark", track, segment)``,
        ``("moving", track, frame)``, ``("camera", frame, 0)`` or
        ``("other", chr, index)``."""
        s = gtsam.Symbol(int(key))
        c, idx = chr(s.chr()), int(s.index())
        if c == self.camera_symbol:
            return ("camera", idx, 0)
        if self.motion_symbol is not None and c == self.motion_symbol:
            return ("moving", idx >> TRACK_SHIFT, idx & ((1 << TRACK_SHIFT) - 1))
        if c == self.object_symbol:
            sub = idx & ((1 << TRACK_SHIFT) - 1)
            if self.motion_symbol is None and sub & MOVING_BIT:
                return ("moving", idx >> TRACK_SHIFT, sub & MAX_SUB)
            return ("landmark", idx >> TRACK_SHIFT, sub)
        return ("other", ord(c), idx)

    def track_of(self, key: int) -> int | None:
        kind, a, _ = self.decode(key)
        return a if kind in ("landmark", "moving") else None


def _check(track_id: int, sub: int) -> None:
    if not 0 <= int(track_id) <= MAX_TRACK_ID:
        raise ValueError(f"track id {track_id} outside [0, {MAX_TRACK_ID}]")
    if not 0 <= int(sub) <= MAX_SUB:
        raise ValueError(f"frame/segment {sub} outside [0, {MAX_SUB}]")


def key_label(key: int) -> str:
    """A readable name of any key (``l12/0``-style for egograph keys is not
    assumed: this prints GTSAM's ``chr`` + index)."""
    s = gtsam.Symbol(int(key))
    return f"{chr(s.chr())}{s.index()}"


DEFAULT_KEYS = KeyScheme()
