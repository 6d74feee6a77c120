"""Feed your own frames (RGB, depth, masks, K, pose) to egograph one by one and
read the current object map.

    python docs/examples/own_frames.py [SEQ]

Here the arrays come from a sequence folder (a synthetic one is generated if
none is given), but any source works: build an ``egograph.types.Frame`` from
numpy arrays in metres, OpenCV camera axes, camera-to-world pose.
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

from egograph.config import Config
from egograph.io.sequence import open_sequence
from egograph.mapper import ObjectMapper
from egograph.types import CameraIntrinsics, Frame


def my_frames(seq_path):
    """Stand-in for your camera: yields (rgb, depth, mask, T_world_camera, t_ns)."""
    seq = open_sequence(seq_path)
    for i in range(len(seq)):
        f = seq.frame(i)
        yield f.rgb, f.depth, f.mask, f.T_world_camera, f.timestamp_ns


def main(seq_path=None):
    if seq_path is None:
        from egograph.synth import generate

        seq_path = Path(tempfile.mkdtemp()) / "tiny"
        generate("tiny", seed=0, out=seq_path, progress=False)
    K = open_sequence(seq_path).intrinsics  # or CameraIntrinsics(fx, fy, cx, cy, width, height)
    assert isinstance(K, CameraIntrinsics)

    cfg = Config()  # the paper's defaults (configs/dense.toml); egograph.config.load_config(path) for a file
    cfg.appearance.embedder = "histhog"  # the light embedder: no model export needed
    mapper = ObjectMapper(K, cfg, mode="online")

    for i, (rgb, depth, mask, T_world_camera, t_ns) in enumerate(my_frames(seq_path)):
        frame = Frame(index=i, timestamp_ns=t_ns, rgb=rgb, T_world_camera=T_world_camera,
                      intrinsics=K, depth=depth.astype(np.float32), mask=mask.astype(np.int32))
        for result in mapper.add(frame):  # results of the frames now complete
            in_view = sum(t.visible for t in result.tracks)
            if result.frame_index % 20 == 0:
                print(f"frame {result.frame_index}: {len(result.tracks)} objects in the map, {in_view} in view")
    mapper.finish()

    objects = mapper.objects()
    for obj in objects:
        c = obj.box.center
        print(f"object {obj.track_id:3d}: centre ({c[0]:+.2f}, {c[1]:+.2f}, {c[2]:+.2f}) m, "
              f"extent {np.round(obj.box.extent, 2)}, {'moved' if obj.moving else 'static'}")
    return objects


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
