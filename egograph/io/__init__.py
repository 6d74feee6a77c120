"""Data in: the sequence folder format and readers of real datasets (ADT, Aria MPS, TUM, KITTI)."""

from egograph.io.sequence import Sequence, SequenceWriter, open_sequence

__all__ = ["Sequence", "SequenceWriter", "open_sequence"]
