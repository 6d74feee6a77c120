"""Table 2 on egograph's synthetic sequences: the full sparse variant, without
2D dynamic anchoring, without interaction-guided dynamics, and the dense
variant, with AP/F1 @[.05:.05:.50] and held-object id survival.

    python -m egograph.sparse.ablation --out /tmp/sparse-ablation [--frames 400] [--size 320x240]

(``configs/bench/sparse.toml`` runs the same rows through ``egograph bench``;
this script adds the survival counts and more interactions per sequence.)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

VARIANTS = {
    "sparse-full": ("configs/sparse.toml", {}),
    "sparse-no-anchoring": ("configs/sparse.toml", {"sparse.anchoring": False}),
    "sparse-no-dynamics": ("configs/sparse.toml", {"sparse.dynamics": False, "sparse.anchoring": False}),
    "dense": ("configs/dense.toml", {"pipeline.mode": "heuristic"}),
}
SEQUENCES = {"apartment-noisy": 0, "kitchen-busy": 1}


def main(argv: list[str] | None = None) -> None:
    from egograph.config import load_config
    from egograph.eval.report import evaluate_run
    from egograph.pipeline import run_sequence
    from egograph.sparse.survival import held_id_survival
    from egograph.synth import generate

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--interactions", type=int, default=6, help="hand interactions per sequence")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--sequences", default=",".join(SEQUENCES))
    a = ap.parse_args(argv)
    W, H = (int(v) for v in a.size.lower().split("x"))
    root = Path(__file__).resolve().parents[2]
    rows = []
    for preset in a.sequences.split(","):
        seed = SEQUENCES[preset]
        seq = a.out / "seq" / f"{preset}-{seed}-{a.frames}"
        if not (seq / "meta.json").is_file():
            generate(preset, seed, seq, frames=a.frames, size=(W, H), progress=False, interactions=a.interactions)
        for name in a.variants.split(","):
            cfg_path, over = VARIANTS[name]
            run = a.out / "runs" / f"{preset}-{name}"
            s = run_sequence(seq, load_config(root / cfg_path, over), run, progress=False)
            rep = evaluate_run(seq, run).to_dict()
            surv = held_id_survival(seq, run)
            row = {"sequence": preset, "variant": name, "ap": rep.get("ap"), "f1": rep.get("f1"),
                   "tracks": s.num_objects, "fps": round(s.fps, 2), "survival": surv.to_dict()}
            rows.append(row)
            print(f"{preset:16s} {name:20s} AP {row['ap']:.2f}  F1 {row['f1']:.2f}  tracks {s.num_objects:4d}  "
                  f"held ids kept {surv.survived}/{surv.evaluated} (of {surv.interactions} interactions)  "
                  f"{s.fps:.1f} frames/s", flush=True)
    (a.out / "ablation.json").write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
