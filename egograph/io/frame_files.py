"""The per-frame files of a sequence folder (``rgb/``, ``depth/``, ``masks/``,
``hands/``, ``points/``): one reader per file kind, each checking dtype,
shape and size and naming the file and frame of a problem.

:class:`~egograph.io.sequence.Sequence` and :mod:`egograph.io.validate` both
read through these functions, so the validator applies exactly the reader's
rules (``docs/format.md``).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from egograph.errors import InputError
from egograph.io.checks import depth_scale_problem, mask_ids

DEPTH_SCALE_MM = 1000.0


def frame_name(index: int) -> str:
    return f"{index:06d}"


# --------------------------------------------------------------------------- images


def _imread(path: Path, frame: int, flags: int) -> np.ndarray:
    if not path.is_file():
        raise InputError("file is missing", path, frame)
    img = cv2.imread(str(path), flags)
    if img is None:
        raise InputError("cannot decode image (corrupt or truncated file)", path, frame)
    return img


def _npyread(path: Path, frame: int) -> np.ndarray:
    if not path.is_file():
        raise InputError("file is missing", path, frame)
    try:
        return np.load(path, allow_pickle=False)
    except Exception as e:  # numpy raises ValueError/OSError/EOFError for bad files
        raise InputError(f"cannot read .npy ({type(e).__name__}: {e})", path, frame) from None


def _find(folder: Path, stem: str, exts: tuple[str, ...]) -> Path | None:
    for ext in exts:
        p = folder / f"{stem}{ext}"
        if p.is_file():
            return p
    return None


# --------------------------------------------------------------------------- per-file readers
# One function per file kind, shared by Sequence and egograph.io.validate so
# that the validator applies exactly the reader's rules. ``size`` is (width,
# height) from intrinsics.json, or None to skip the size check.


def _check_size(arr: np.ndarray, size: tuple[int, int] | None, path: Path, index: int) -> None:
    if size is None:
        return
    h, w = arr.shape[:2]
    if (w, h) != tuple(size):
        raise InputError(f"image is {w}x{h} but intrinsics.json says {size[0]}x{size[1]}", path, index)


def find_frame_file(folder: Path, index: int, exts: tuple[str, ...]) -> Path:
    """The file of frame ``index`` in ``folder`` (first extension that exists);
    raises :class:`InputError` (naming the first candidate) when none does."""
    p = _find(folder, frame_name(index), exts)
    if p is None:
        raise InputError("file is missing", folder / f"{frame_name(index)}{exts[0]}", index)
    return p


def read_rgb_file(p: Path, index: int, size: tuple[int, int] | None = None) -> np.ndarray:
    """RGB image (H, W, 3) uint8, RGB order, from a PNG/JPEG."""
    img = _imread(p, index, cv2.IMREAD_UNCHANGED)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] not in (3, 4):
        raise InputError(f"RGB image must be 8-bit with 3 channels, got {img.dtype} {img.shape}", p, index)
    _check_size(img, size, p, index)
    return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB)


def read_depth_file(p: Path, index: int, size: tuple[int, int] | None = None, check_scale: bool = True) -> np.ndarray:
    """Depth (H, W) float32 metres from uint16 millimetre PNG or float .npy.
    With ``check_scale``, a depth image in the wrong unit (a PNG in metres, an
    .npy in millimetres: :func:`egograph.io.checks.depth_scale_problem`) is an
    :class:`InputError` naming the unit found and the unit expected."""
    if p.suffix == ".png":
        raw = _imread(p, index, cv2.IMREAD_UNCHANGED)
        if raw.dtype != np.uint16 or raw.ndim != 2:
            raise InputError(f"depth PNG must be single-channel uint16 millimetres, got {raw.dtype} {raw.shape}", p, index)
        depth = raw.astype(np.float32) / np.float32(DEPTH_SCALE_MM)
    else:
        depth = _npyread(p, index)
        if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
            raise InputError(f"depth .npy must be a 2D float array in metres, got {depth.dtype} {depth.shape}", p, index)
        depth = depth.astype(np.float32, copy=False)
    _check_size(depth, size, p, index)
    if check_scale and (err := depth_scale_problem(depth, p, index)) is not None:
        raise err
    return depth


def read_mask_file(p: Path, index: int, size: tuple[int, int] | None = None) -> np.ndarray:
    """Instance ids (H, W) from uint8/uint16 PNG or integer .npy: int32, or
    int64 when an id does not fit int32 (ids are kept exactly; uint64 ids
    above 2^63 - 1 are an :class:`InputError`, see :func:`egograph.io.checks.mask_ids`)."""
    if p.suffix == ".png":
        raw = _imread(p, index, cv2.IMREAD_UNCHANGED)
        if raw.ndim != 2 or raw.dtype not in (np.uint8, np.uint16):
            raise InputError(f"mask PNG must be single-channel uint8/uint16 ids, got {raw.dtype} {raw.shape}", p, index)
    else:
        raw = _npyread(p, index)
        if raw.ndim != 2 or not np.issubdtype(raw.dtype, np.integer):
            raise InputError(f"mask .npy must be a 2D integer array, got {raw.dtype} {raw.shape}", p, index)
    _check_size(raw, size, p, index)
    return mask_ids(raw, p, index)


def read_hand_file(p: Path, index: int, size: tuple[int, int] | None = None) -> np.ndarray:
    """Hand mask (H, W) uint8 from a single-channel 8-bit PNG."""
    raw = _imread(p, index, cv2.IMREAD_UNCHANGED)
    if raw.ndim != 2 or raw.dtype != np.uint8:
        raise InputError(f"hand mask must be a single-channel uint8 PNG, got {raw.dtype} {raw.shape}", p, index)
    _check_size(raw, size, p, index)
    return raw


def read_points_file(p: Path, index: int) -> np.ndarray:
    """Sparse world points (N, 3) float32 from .npy."""
    pts = _npyread(p, index)
    if pts.ndim != 2 or pts.shape[1] != 3 or not (np.issubdtype(pts.dtype, np.floating) or np.issubdtype(pts.dtype, np.integer)):
        raise InputError(f"sparse points must be a numeric (N, 3) array, got {pts.dtype} {pts.shape}", p, index)
    return pts.astype(np.float32, copy=False)
