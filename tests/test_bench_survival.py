"""The "Held ids survived" column: summed over sequences, shown only by suites that count it."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

from egograph.bench import COLUMNS, format_table, run_suite
from egograph.bench import jobs, results
from egograph.bench.table import sum_survival

REPO = Path(__file__).resolve().parents[1]


def _row(**kw):
    r = {c.key: None for c in COLUMNS}
    r.update(kw)
    return r


def test_column_is_shown_only_when_a_row_has_it():
    plain = format_table([("a", _row(ap=1.0)), ("b", _row(ap=2.0))])
    assert "Held ids" not in plain and plain.splitlines()[0].count("|") == 16
    text = format_table([("full", _row(ap=1.0, held_ids=(7, 9))), ("dense", _row(ap=2.0))])
    lines = text.splitlines()
    assert lines[0].endswith("| Motion R | Held ids survived | fps |")
    assert lines[2] == "| full | – | – | – | – | – | – | – | – | 1.00 | – | – | – | – | 7/9 | – |"
    assert lines[3] == "| dense | – | – | – | – | – | – | – | – | **2.00** | – | – | – | – | – | – |"


def test_sum_survival():
    assert sum_survival([None, {}]) is None
    assert sum_survival([{"interactions": 3, "evaluated": 2, "survived": 1, "details": []}, None,
                         {"interactions": 10, "evaluated": 8, "survived": 6}]) == {"interactions": 13, "evaluated": 10, "survived": 7}


SUITE = f"""
[suite]
name = "surv"
config = "{REPO / 'configs' / 'dense.toml'}"
survival = true

[[sequences]]
name = "A"
preset = "tiny"
frames = 11

[[sequences]]
name = "B"
preset = "tiny"
seed = 1
frames = 21

[methods.heur]
label = "Heuristic"
overrides = {{ pipeline.mode = "heuristic" }}
"""

# (sequence) -> (interactions, evaluated, survived)
COUNTS = {"A": (3, 2, 1), "B": (10, 8, 6)}


def test_suite_sums_survival_over_sequences(tmp_path, monkeypatch):
    def generate(preset, seed, out, frames, size):
        out.mkdir(parents=True)
        (out / "meta.json").write_text(json.dumps({"name": "A" if seed == 0 else "B"}))

    def run_sequence(seq, cfg, out, max_frames):
        out.mkdir(parents=True)
        (out / "which").write_text(json.loads((Path(seq) / "meta.json").read_text())["name"])
        return SimpleNamespace(to_dict=lambda: {"fps": 10.0})

    def evaluate_run(seq, run):
        radii = ("0.1", "0.2", "0.3", "0.6", "0.9", "1.2")
        (Path(run) / "metrics.json").write_text(json.dumps({
            "schema_version": 1, "pcl": {**{r: None for r in radii}, "avg": None},
            "pcl_curve": {"frames": [0, 1], **{r: [None, None] for r in radii}, "avg": [None, None]},
            "ap": 1.0, "f1": None, "ap_per_iou": {"0.25": 1.0}, "f1_per_iou": {"0.25": None},
            "motion": {"precision": None, "recall": None, "tp": 0, "fp": 0, "fn": 0},
            "trajectory": None, "counts": {"tracks": 1}}))

    def survival(seq, run):
        n, e, s = COUNTS[(Path(run) / "which").read_text()]
        return {"interactions": n, "evaluated": e, "survived": s, "details": []}

    monkeypatch.setattr(jobs, "_synth_generate", generate)
    monkeypatch.setattr(jobs, "_run_sequence", run_sequence)
    monkeypatch.setattr(jobs, "_evaluate_run", evaluate_run)
    monkeypatch.setattr(jobs, "_held_id_survival", survival)
    monkeypatch.setattr(results, "_plotters", lambda: None)
    suite = tmp_path / "s.toml"
    suite.write_text(SUITE)
    res = run_suite(suite, out=tmp_path / "out", workers=1, progress=False)
    assert res.mean("heur")["survival"] == {"interactions": 13, "evaluated": 10, "survived": 7}
    assert res.mean("heur")["row"]["held_ids"] == (7, 10)
    data = json.loads((tmp_path / "out" / "results.json").read_text())
    assert data["mean"]["heur"]["survival"]["survived"] == 7
    assert {r["sequence"]: r["survival"]["evaluated"] for r in data["runs"]} == {"A": 2, "B": 8}
    md = (tmp_path / "out" / "table.md").read_text()
    assert "| Heuristic | – | – | – | – | – | – | – | – | 1.00 | – | – | – | – | 7/10 | 10.0 |" in md
    assert "| Heuristic | – | – | – | – | – | – | – | – | 1.00 | – | – | – | – | 1/2 | 10.0 |" in md  # sequence A
    # the same suite without survival = true: no column, nothing counted
    suite.write_text(SUITE.replace("survival = true\n", ""))
    res = run_suite(suite, out=tmp_path / "out2", workers=1, progress=False)
    assert "survival" not in res.mean("heur") and "Held ids" not in (tmp_path / "out2" / "table.md").read_text()
    assert all(r.survival is None for r in res.records)
