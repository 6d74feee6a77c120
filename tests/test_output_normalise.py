"""normalise_line (offline re-derivation) rounds like the streamed writer, one object at a time or all at once."""

import copy
import json

import numpy as np

from egograph.output import schema


def _one_by_one(line: dict) -> dict:
    d = dict(line)
    d["T_world_camera"] = schema._r(np.asarray(d["T_world_camera"], dtype=np.float64).reshape(16), schema.DECIMALS["pose"])
    objs = []
    for o in d["objects"]:
        o = dict(o)
        for k, dec in (("center", "position"), ("extent", "position"), ("quat_wxyz", "quat")):
            o[k] = schema._r(o[k], schema.DECIMALS[dec])
        if o.get("cov_center") is not None:
            o["cov_center"] = schema._r(o["cov_center"], schema.DECIMALS["cov"])
        objs.append(o)
    d["objects"] = objs
    return d


def test_normalise_line_rounds_every_object_as_one_by_one_would():
    rng = np.random.default_rng(0)
    for trial in range(200):
        objs = []
        for i in range(int(rng.integers(0, 9))):
            c = rng.normal(size=3) * rng.choice([1e-9, 1.0, 1e3])
            if rng.random() < 0.15:
                c[0] = np.nan  # non-finite -> null
            if rng.random() < 0.15:
                c[1] = -0.0  # -> 0.0
            objs.append({"id": i, "center": c.tolist(), "extent": np.abs(rng.normal(size=3)).tolist(),
                         "quat_wxyz": rng.normal(size=4).tolist(),
                         "cov_center": None if rng.random() < 0.3 else rng.normal(size=(3, 3)).tolist()})
        line = {"frame": trial, "T_world_camera": rng.normal(size=16).tolist(), "objects": objs}
        assert json.dumps(schema.normalise_line(copy.deepcopy(line))) == json.dumps(_one_by_one(copy.deepcopy(line)))


def test_normalise_line_copes_with_ragged_values():
    line = {"frame": 0, "T_world_camera": np.eye(4).ravel().tolist(),
            "objects": [{"id": 1, "center": [1.23456789, 2, 3], "extent": [1, 1, 1], "quat_wxyz": [1, 0, 0, 0],
                         "cov_center": None},
                        {"id": 2, "center": [1.0, 2.0], "extent": [1, 1, 1], "quat_wxyz": [1, 0, 0, 0], "cov_center": None}]}
    out = schema.normalise_line(line)
    assert out["objects"][0]["center"] == _one_by_one(line)["objects"][0]["center"]
    assert out["objects"][1]["center"] == [1.0, 2.0]
