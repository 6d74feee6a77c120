"""``egograph export RUN --format ply|adt-csv|json``: a run's map in other formats.

- ``ply``: ``objects.ply`` (every object's points, coloured by track id) and
  ``boxes.ply`` (every final box as a coloured line set, 12 edges per box).
- ``adt-csv``: the Aria Digital Twin ground-truth files ``scene_objects.csv``
  (object poses ``T_world_object``; one row at ``timestamp[ns] = -1`` for a
  static object, one row per frame for an object that moved),
  ``3d_bounding_box.csv`` (the box in the object's frame) and an ADT-style
  ``instances.json``, so ADT tooling (``projectaria_tools``'
  ``AriaDigitalTwinDataProvider``) reads egograph's map like ADT ground truth.
  The object frame is the box frame: centre at the box centre, axes along the
  box axes, so the local box is ``[-extent/2, extent/2]``.
- ``json``: one self-contained scene file: boxes with corners, points, moving
  objects' trajectories, the camera path, and the run's summary and metrics.
"""

from __future__ import annotations

import csv
import logging
from pathlib import Path

import numpy as np

from egograph.errors import InputError
from egograph.types import OrientedBox
from egograph.output.atomic import (
    OutputError,
    atomic_path,
    atomic_write_json,
    atomic_write_text,
    ensure_folder,
    native_stderr_silenced,
    verify_ply,
)
from egograph.output.ply import id_color
from egograph.output.readers import (
    check_run_complete,
    read_metrics,
    read_object_points,
    read_scene,
    read_summary,
    read_tracks,
    scene_boxes,
)
from egograph.output.schema import DECIMALS, _r

log = logging.getLogger("egograph.output")

FORMATS = ("ply", "adt-csv", "json")

#: Column names of ADT's files, exactly as in ADT_2023 v2.0 (checked against
#: ``tests/data/adt_sample``).
ADT_SCENE_OBJECTS_COLUMNS = [
    "object_uid",
    "timestamp[ns]",
    "t_wo_x[m]",
    "t_wo_y[m]",
    "t_wo_z[m]",
    "q_wo_w",
    "q_wo_x",
    "q_wo_y",
    "q_wo_z",
]
ADT_3D_BOX_COLUMNS = [
    "object_uid",
    "timestamp[ns]",
    "p_local_obj_xmin[m]",
    "p_local_obj_xmax[m]",
    "p_local_obj_ymin[m]",
    "p_local_obj_ymax[m]",
    "p_local_obj_zmin[m]",
    "p_local_obj_zmax[m]",
]
ADT_STATIC_TIMESTAMP = -1

#: The 12 edges of a box as index pairs into :meth:`OrientedBox.corners`
#: (corner k has signs ((k>>2)&1, (k>>1)&1, k&1) for x, y, z).
BOX_EDGES = np.array(
    [[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7], [0, 4], [1, 5], [2, 6], [3, 7]],
    dtype=np.int64,
)


def export_run(run: str | Path, fmt: str, out: str | Path | None = None) -> list[Path]:
    """Export run folder ``run`` in format ``fmt`` into ``out`` (default
    ``RUN/export-<fmt>``). Returns the files written."""
    run = Path(run)
    if fmt not in FORMATS:
        raise InputError(f"unknown export format {fmt!r} (one of {', '.join(FORMATS)})", run)
    if not run.is_dir():
        raise InputError("run folder does not exist", run)
    check_run_complete(run)  # never export the mixed files of an unfinished run
    scene = read_scene(run)
    out = run / f"export-{fmt}" if out is None else Path(out)
    ensure_folder(out)
    if fmt == "ply":
        return export_ply(run, scene, out)
    if fmt == "adt-csv":
        return export_adt_csv(run, scene, out)
    return [export_json(run, scene, out)]


# --------------------------------------------------------------------------- helpers


def _moving_ids(scene: dict) -> set[int]:
    return {int(o["id"]) for o in scene["objects"] if o.get("moving_intervals")}


def object_trajectories(run: Path, ids: set[int]) -> dict[int, list[tuple[int, int, list[float], list[float]]]]:
    """``{id: [(frame, timestamp_ns, center, quat_wxyz), ...]}`` of the
    objects ``ids`` over every frame of ``tracks.jsonl`` they appear in
    (streamed; only these objects are kept)."""
    traj: dict[int, list] = {i: [] for i in ids}
    if not ids:
        return traj
    for line in read_tracks(run):
        for o in line["objects"]:
            i = int(o["id"])
            if i in traj:
                traj[i].append((int(line["frame"]), int(line["timestamp_ns"]), o["center"], o["quat_wxyz"]))
    return traj


def box_line_set(boxes: dict[int, OrientedBox]):
    """One open3d LineSet of all boxes, each coloured by its id."""
    import open3d as o3d

    ids = sorted(boxes)
    if not ids:
        return o3d.geometry.LineSet()
    corners = np.concatenate([boxes[i].corners() for i in ids])  # (8N, 3)
    offsets = (np.arange(len(ids)) * 8)[:, None, None]
    lines = (BOX_EDGES[None] + offsets).reshape(-1, 2)
    colors = np.repeat(id_color(np.array(ids)), len(BOX_EDGES), axis=0)
    ls = o3d.geometry.LineSet(o3d.utility.Vector3dVector(corners), o3d.utility.Vector2iVector(lines))
    ls.colors = o3d.utility.Vector3dVector(colors)
    return ls


def _write_o3d(path: Path, geom, kind: str) -> Path:
    """An open3d point cloud or line set as a binary PLY, written atomically
    and checked against its header (open3d reports success on a full disk)."""
    import open3d as o3d

    expected = {"vertex": len(geom.points)}
    if kind == "lines":
        expected["edge"] = len(geom.lines)
    with atomic_path(path, verify=verify_ply(expected)) as tmp, native_stderr_silenced():
        if kind == "points":
            ok = o3d.io.write_point_cloud(str(tmp), geom, write_ascii=False, compressed=False)
        else:
            ok = o3d.io.write_line_set(str(tmp), geom, write_ascii=False, compressed=False)
        if not ok:
            raise OutputError(path, "open3d could not write it")
    return path


# --------------------------------------------------------------------------- ply


def export_ply(run: Path, scene: dict, out: Path) -> list[Path]:
    import open3d as o3d

    ids = [int(o["id"]) for o in scene["objects"]]
    clouds = [(i, read_object_points(run, i)) for i in ids]
    pts = np.concatenate([p for _, p in clouds]) if clouds else np.zeros((0, 3))
    cols = (
        np.concatenate([np.tile(id_color(i), (len(p), 1)) for i, p in clouds]) if clouds else np.zeros((0, 3))
    )
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.colors = o3d.utility.Vector3dVector(cols)
    written = []
    if len(pts):
        written.append(_write_o3d(out / "objects.ply", pc, "points"))
    else:
        log.warning("%s: no object points (run with pipeline.write_points = true); objects.ply not written", run)
    written.append(_write_o3d(out / "boxes.ply", box_line_set(scene_boxes(scene)), "lines"))
    return written


# --------------------------------------------------------------------------- ADT csv


def _fmt(v: float) -> str:
    return repr(float(v) + 0.0)


def export_adt_csv(run: Path, scene: dict, out: Path) -> list[Path]:
    moving = _moving_ids(scene)
    traj = object_trajectories(run, moving)
    pose_rows: list[list[str]] = []
    box_rows: list[list[str]] = []
    instances: dict[str, dict] = {}
    for o in scene["objects"]:
        uid = int(o["id"])
        poses = (
            [(ts, c, q) for _, ts, c, q in traj[uid]] if uid in moving and traj[uid] else [(ADT_STATIC_TIMESTAMP, o["center"], o["quat_wxyz"])]
        )
        for ts, c, q in poses:
            pose_rows.append([str(uid), str(int(ts)), *map(_fmt, c), *map(_fmt, q)])
        half = np.round(np.asarray(o["extent"], dtype=np.float64) / 2.0, DECIMALS["position"] + 1)
        box_rows.append(
            [str(uid), str(ADT_STATIC_TIMESTAMP), _fmt(-half[0]), _fmt(half[0]), _fmt(-half[1]), _fmt(half[1]), _fmt(-half[2]), _fmt(half[2])]
        )
        gt = o.get("gt_id")
        instances[str(uid)] = {
            "instance_id": uid,
            "instance_name": f"egograph_track_{uid}",
            "prototype_name": f"egograph_track_{uid}",
            "category": "unknown",
            "category_uid": 0,
            "motion_type": "dynamic" if uid in moving else "static",
            "instance_type": "object",
            "rigidity": "rigid",
            "rotational_symmetry": {"is_annotated": False},
            "canonical_pose": {"up_vector": [0, 1, 0], "front_vector": [0, 0, 1]},
            "egograph": {"gt_id": gt, "mask_id": o.get("mask_id"), "num_points": o.get("num_points")},
        }
    p1 = atomic_write_text(out / "scene_objects.csv", _csv_text(ADT_SCENE_OBJECTS_COLUMNS, pose_rows))
    p2 = atomic_write_text(out / "3d_bounding_box.csv", _csv_text(ADT_3D_BOX_COLUMNS, box_rows))
    p3 = atomic_write_json(out / "instances.json", instances, indent=1)
    return [p1, p2, p3]


def _csv_text(header: list[str], rows: list[list[str]]) -> str:
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def read_adt_scene_objects(path: str | Path) -> dict[int, list[tuple[int, np.ndarray]]]:
    """ADT ``scene_objects.csv`` -> ``{uid: [(timestamp_ns, T_world_object 4x4), ...]}``
    (works on ADT's own files and on this module's export)."""
    from egograph.geometry import pose_from_tq

    path = Path(path)
    out: dict[int, list] = {}
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        if r.fieldnames != ADT_SCENE_OBJECTS_COLUMNS:
            raise InputError(f"columns {r.fieldnames} are not ADT's {ADT_SCENE_OBJECTS_COLUMNS}", path)
        for k, row in enumerate(r):
            try:
                t = np.array([float(row[c]) for c in ADT_SCENE_OBJECTS_COLUMNS[2:5]])
                q = np.array([float(row[c]) for c in ADT_SCENE_OBJECTS_COLUMNS[5:9]])
                T = pose_from_tq(t, q / np.linalg.norm(q))
                out.setdefault(int(row["object_uid"]), []).append((int(row["timestamp[ns]"]), T))
            except (ValueError, TypeError, ZeroDivisionError) as e:
                raise InputError(f"row {k + 2}: {e}", path) from None
    return out


def read_adt_boxes(path: str | Path) -> dict[int, np.ndarray]:
    """ADT ``3d_bounding_box.csv`` -> ``{uid: [xmin, xmax, ymin, ymax, zmin, zmax]}`` (static rows)."""
    path = Path(path)
    out: dict[int, np.ndarray] = {}
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        if r.fieldnames != ADT_3D_BOX_COLUMNS:
            raise InputError(f"columns {r.fieldnames} are not ADT's {ADT_3D_BOX_COLUMNS}", path)
        for k, row in enumerate(r):
            try:
                out[int(row["object_uid"])] = np.array([float(row[c]) for c in ADT_3D_BOX_COLUMNS[2:]])
            except (ValueError, TypeError) as e:
                raise InputError(f"row {k + 2}: {e}", path) from None
    return out


# --------------------------------------------------------------------------- json


def export_json(run: Path, scene: dict, out: Path) -> Path:
    moving = _moving_ids(scene)
    traj = object_trajectories(run, moving)
    boxes = scene_boxes(scene)
    objects = []
    for o in scene["objects"]:
        i = int(o["id"])
        d = dict(o)
        d["corners"] = _r(boxes[i].corners(), DECIMALS["position"])
        d["points"] = _r(read_object_points(run, i), 4)
        d["trajectory"] = [
            {"frame": f, "timestamp_ns": ts, "center": c, "quat_wxyz": q} for f, ts, c, q in traj.get(i, [])
        ]
        objects.append(d)
    metrics = read_metrics(run)
    doc = {
        "format": "egograph-scene-export",
        "schema_version": scene["schema_version"],
        "conventions": "metres, right-handed world frame; boxes: centre, wxyz quaternion of the box axes, full side lengths",
        **{k: scene[k] for k in ("sequence", "mode", "tracker", "num_frames") if k in scene},
        "objects": objects,
        "camera_path": scene.get("camera_path", []),
        "summary": read_summary(run),
        "metrics": metrics,
    }
    return atomic_write_json(out / "scene_export.json", doc, indent=None)
