"""EgoTrack3D-Sparse (Sec. 3.2): predicted masks + sparse world points -> 3D boxes -> tracks.

- :mod:`egograph.sparse.segment`: the :class:`Segmenter` interface and box prompts;
- :mod:`egograph.sparse.lifting`: the :class:`BoxLifter` interface,
  :class:`GeometricBoxLifter` (default) and :class:`OnnxBoxLifter` (BoxerNet-compatible);
- :mod:`egograph.sparse.hands`: interaction-guided dynamics (hand masks or MPS palms);
- :mod:`egograph.sparse.anchoring`: the dynamic mask associator (LK / SAM2 propagation);
- :mod:`egograph.sparse.frontend`, :mod:`egograph.sparse.tracker`: the variant's
  front end and tracker, selected by ``pipeline.variant = "sparse"``;
- :mod:`egograph.sparse.survival`: do held objects keep their id through an interaction?

See ``docs/sparse.md``.
"""

from egograph.sparse.config import SparseConfig, sparse_config

__all__ = ["SparseConfig", "sparse_config"]
