"""Where bad input stops a run and where it is skipped (``docs/reliability.md``).

- Sequence-level problems fail **before any work** with an
  :class:`~egograph.errors.InputError` naming the file: everything
  :class:`~egograph.io.sequence.Sequence` checks at open (meta, intrinsics,
  every pose finite with a unit quaternion, strictly increasing timestamps,
  frame count), plus :func:`preflight`: the folders the dense front end needs
  exist and the first frame's images have the size ``intrinsics.json`` says.
- Frame-local problems (a missing, corrupt or truncated image in the middle,
  an image of the wrong size, a frame the front end or tracker rejects) skip
  that frame: :func:`read_frame` logs one warning naming the file and frame
  and the run goes on (the frame gets no ``tracks.jsonl`` line).
- Plausible-but-suspicious input (a camera that jumps metres between frames)
  is processed, with a warning naming ``poses.txt`` and the frame.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np

from egograph.errors import InputError
from egograph.io.sequence import Sequence, find_frame_file
from egograph.types import Frame

log = logging.getLogger("egograph.reliability")

#: a camera step longer than this between consecutive frames is reported (metres)
MAX_CAMERA_STEP_M = 1.0


def pose_jumps(T: np.ndarray, max_step_m: float = MAX_CAMERA_STEP_M,
               max_turn_rad: float | None = None) -> list[tuple[int, float, float]]:
    """Frames ``i`` whose camera moved more than ``max_step_m`` (or, when
    given, turned more than ``max_turn_rad``) since frame ``i - 1``:
    ``(i, step_m, turn_rad)``. ``T`` is (N, 4, 4) ``T_world_camera``;
    vectorised over all frames. (Fast head turns of ~100 deg between frames
    occur in real and synthetic data, so by default only steps count.)"""
    T = np.asarray(T, dtype=np.float64)
    if len(T) < 2:
        return []
    step = np.linalg.norm(T[1:, :3, 3] - T[:-1, :3, 3], axis=1)
    # relative rotation angle from trace(R_{i-1}^T R_i) = 1 + 2 cos(theta)
    tr = np.einsum("nji,nji->n", T[:-1, :3, :3], T[1:, :3, :3])
    turn = np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))
    with np.errstate(invalid="ignore"):
        bad = np.flatnonzero((step > max_step_m) | (turn > (np.inf if max_turn_rad is None else max_turn_rad)))
    return [(int(i) + 1, float(step[i]), float(turn[i])) for i in bad]


def preflight(seq: Sequence, num_frames: int, dense: bool = True) -> None:
    """Sequence-level checks before any work (raises :class:`InputError`),
    and warnings for camera jumps."""
    root = seq.root
    if dense:
        for folder in ("rgb", "depth", seq.mask_dir):
            if not seq.has(folder):
                raise InputError("folder is missing (the dense front end needs rgb, depth and masks)", root / folder)
    W, H = seq.size
    # the RGB images of the first frames fix the image size: when none of the
    # first (up to 3) that decode has the intrinsics' size, the intrinsics are wrong
    sizes: list[tuple[Path, int, int, int]] = []
    for i in range(min(num_frames, 8)):
        try:
            p = find_frame_file(root / "rgb", i, (".png", ".jpg"))
        except InputError:
            continue
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is not None:
            sizes.append((p, i, img.shape[1], img.shape[0]))
        if len(sizes) == 3:
            break
    if sizes and all((w, h) != (W, H) for _, _, w, h in sizes):
        p, i, w, h = sizes[0]
        raise InputError(f"image is {w}x{h} but intrinsics.json says {W}x{H} (intrinsics do not match the images)", p, i)
    for i, step, turn in pose_jumps(seq.poses[:num_frames]):
        log.warning("%s, frame %d: camera jumps %.2f m / %.0f deg since the previous frame",
                    root / "poses.txt", i, step, np.degrees(turn))


def read_frame(seq: Sequence, index: int) -> tuple[Frame | None, str | None]:
    """Frame ``index``, or ``(None, reason)`` when a frame-local problem
    (missing/corrupt/truncated file, wrong image size, invalid pose) makes it
    unreadable; the reason names the file and the frame and is logged."""
    try:
        return seq.frame(index), None
    except InputError as e:
        log.warning("%s: frame skipped", e)
        return None, str(e)
    except (OSError, ValueError, cv2.error) as e:  # a reader that failed below the InputError layer
        msg = f"{seq.root}, frame {index}: cannot read frame ({type(e).__name__}: {e})"
        log.warning("%s: frame skipped", msg)
        return None, msg


__all__ = ["preflight", "read_frame", "pose_jumps", "MAX_CAMERA_STEP_M"]
