"""The ``egograph`` command line.

Every command has ``--help``; on failure a command prints one line
``egograph <command>: error: <reason>`` to stderr and exits non-zero (2 for
bad input or arguments or an output that cannot be written, naming the path
and the OS error; 1 for an internal fault; ``--verbose`` adds the
traceback). A non-empty ``--out`` is refused unless ``--overwrite`` (or, for
``run``, ``--resume``): ``docs/outputs.md``. Implementations live in their own modules and are imported
lazily, so ``egograph --help`` is fast.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from egograph.errors import EgographError

#: ``egograph synth --preset`` names, as in egograph/synth/presets.py (a test keeps them equal; the
#: presets module is not imported here so that ``egograph --help`` stays fast)
SYNTH_PRESETS = ("tiny", "tabletop", "apartment", "kitchen-busy", "kitchen-handling", "apartment-drift",
                 "apartment-noisy", "apartment-vio", "kitchen-vio", "house-vio-long", "aria-walk")

log = logging.getLogger("egograph")


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = text.lower().split("x")
        w_i, h_i = int(w), int(h)
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WxH, e.g. 512x512, got {text!r}") from None
    if w_i < 16 or h_i < 16:
        raise argparse.ArgumentTypeError("size must be at least 16x16")
    return w_i, h_i


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def _override(text: str) -> tuple[str, object]:
    import tomllib

    key, sep, value = text.partition("=")
    if not sep or "." not in key:
        raise argparse.ArgumentTypeError(f"--set takes section.key=value, got {text!r}")
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    return key.strip(), parsed


def _os_error_line(e: OSError, args: argparse.Namespace) -> str:
    """The path(s) and the OS error; an error without a path (a failed write)
    names the command's output."""
    from egograph.output.atomic import describe_os_error, os_error_line

    if e.filename is None and getattr(args, "out", None) is not None:
        return f"{args.out}: {describe_os_error(e)}"
    return os_error_line(e)


# --------------------------------------------------------------------------- commands


def cmd_synth(args: argparse.Namespace) -> int:
    from egograph.synth import generate

    info = generate(
        preset=args.preset,
        seed=args.seed,
        out=args.out,
        frames=args.frames,
        size=args.size,
        progress=not args.quiet,
        mask_ids=args.mask_ids,
        overwrite=args.overwrite,
    )
    if not args.quiet:
        print(f"wrote {info.num_frames} frames, {info.num_objects} objects, "
              f"{info.num_interactions} interactions to {args.out}")
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    from egograph.io.adt import convert_adt

    report = convert_adt(args.src, args.out, progress=not args.quiet)
    if not args.quiet:
        print(report.summary())
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from egograph.io.validate import validate_sequence

    problems = validate_sequence(args.seq, progress=not args.quiet)
    for p in problems:
        print(p, file=sys.stderr)
    if problems:
        print(f"{args.seq}: {len(problems)} problem(s)", file=sys.stderr)
        return 2
    if not args.quiet:
        print(f"{args.seq}: ok")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from egograph.config import load_config
    from egograph.pipeline import run_sequence

    overrides = dict(args.set or [])
    if args.mode:
        overrides["pipeline.mode"] = args.mode
    if args.sequential:
        overrides["pipeline.frontend_process"] = "off"
    cfg = load_config(args.config, overrides)
    summary = run_sequence(
        args.seq,
        cfg,
        out=args.out,
        max_frames=args.frames,
        progress=not args.quiet,
        checkpoint_every=args.checkpoint_every,
        resume=args.resume,
        overwrite=args.overwrite,
    )
    if not args.quiet:
        print(summary.describe())
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from egograph.eval import evaluate_run

    report = evaluate_run(args.seq, args.run)
    if not args.quiet:
        print(report.table())
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from egograph.bench import run_suite

    result = run_suite(args.suite, out=args.out, workers=args.workers, ray_address=args.ray, progress=not args.quiet)
    if not args.quiet:
        print(result.table())
    return 0


def cmd_viz(args: argparse.Namespace) -> int:
    from egograph.viz import render_run

    written = render_run(args.run, seq=args.seq, out=args.out, rerun=args.rerun, overlay=not args.no_overlay)
    if not args.quiet:
        for p in written:
            print(p)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from egograph.output.export import export_run

    written = export_run(args.run, fmt=args.format, out=args.out)
    if not args.quiet:
        for p in written:
            print(p)
    return 0


# --------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    def verbosity(default):
        parent = argparse.ArgumentParser(add_help=False)
        g = parent.add_mutually_exclusive_group()
        g.add_argument("-q", "--quiet", action="store_true", default=default, help="print nothing but errors")
        g.add_argument("-v", "--verbose", action="store_true", default=default, help="debug logging and tracebacks")
        return parent

    # -q/-v work before or after the command: the subcommands' copies default to
    # SUPPRESS so they never overwrite a flag given before the command.
    common = verbosity(argparse.SUPPRESS)
    p = argparse.ArgumentParser(
        prog="egograph",
        description="A persistent 3D map of every object an egocentric camera has seen (EgoTrack3D + GTSAM).",
        parents=[verbosity(False)],
    )
    p.add_argument("--allow-outside-paths", action="store_true",
                   help="accept paths in input files and configs that lead outside their folder (trusted inputs only)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    s = sub.add_parser("synth", parents=[common], help="generate a synthetic sequence with full ground truth")
    s.add_argument("--preset", default="apartment", help=" | ".join(SYNTH_PRESETS) + " (docs/synthetic.md)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True, type=Path, help="output sequence folder (new or empty, or see --overwrite)")
    s.add_argument("--frames", type=_positive_int, default=None, help="number of frames (default: the preset's)")
    s.add_argument("--size", type=_size, default=None, help="image size WxH (default: the preset's)")
    s.add_argument("--overwrite", action="store_true",
                   help="replace a non-empty --out (a sequence folder) whole, once the new sequence is written")
    s.add_argument("--mask-ids", choices=("stable", "per-frame"), default="stable",
                   help="per-frame: masks/ get fresh random ids in every frame (a per-frame segmenter), "
                        "their GT objects in gt/mask_id_frames.jsonl")
    s.set_defaults(func=cmd_synth)

    s = sub.add_parser("convert", parents=[common], help="convert a dataset to the egograph folder format")
    s.add_argument("kind", choices=["adt"], help="source dataset kind")
    s.add_argument("src", type=Path, help="source folder (e.g. an ADT sequence)")
    s.add_argument("out", type=Path, help="output sequence folder")
    s.set_defaults(func=cmd_convert)

    s = sub.add_parser("validate", parents=[common], help="check a sequence folder and report every problem")
    s.add_argument("seq", type=Path)
    s.set_defaults(func=cmd_validate)

    s = sub.add_parser("run", parents=[common], help="track a sequence and estimate the object map")
    s.add_argument("seq", type=Path)
    s.add_argument("--config", default=None, metavar="FILE|NAME",
                   help="config file, or a packaged config's name (dense, sparse); default: the packaged dense.toml")
    s.add_argument("--mode", choices=["heuristic", "online", "online-slam", "offline"], default=None,
                   help="estimator (default: the config's pipeline.mode)")
    s.add_argument("--out", type=Path, required=True,
                   help="run folder for the outputs (new or empty, or see --overwrite and --resume)")
    s.add_argument("--frames", type=_positive_int, default=None, help="process only the first N frames")
    s.add_argument("--set", type=_override, action="append", metavar="SECTION.KEY=VALUE", help="override a config value")
    s.add_argument("--checkpoint-every", type=_positive_int, default=None, metavar="N", help="save resumable state every N frames")
    s.add_argument("--sequential", action="store_true",
                   help="run the front end in this process (pipeline.frontend_process = off; same outputs, slower on 2+ cores)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true", help="continue the unfinished run in --out from its last checkpoint")
    g.add_argument("--overwrite", action="store_true",
                   help="replace a non-empty --out (a run folder) whole, once the new run has finished")
    s.set_defaults(func=cmd_run)

    s = sub.add_parser("eval", parents=[common], help="evaluate a run against the sequence's ground truth")
    s.add_argument("seq", type=Path)
    s.add_argument("run", type=Path)
    s.set_defaults(func=cmd_eval)

    s = sub.add_parser("bench", parents=[common], help="run every method on every sequence of a suite")
    s.add_argument("--suite", default=None, metavar="FILE|NAME",
                   help="suite file, or a packaged suite's name (default, smoke, sparse); default: the packaged default.toml")
    s.add_argument("--out", type=Path, default=None, help="results folder (default ./bench-results/<date>)")
    s.add_argument("--workers", type=_positive_int, default=2, help="local worker processes")
    s.add_argument("--ray", default=None, metavar="ADDRESS", help="run sequences as tasks on a Ray cluster ('local' starts one)")
    s.set_defaults(func=cmd_bench)

    s = sub.add_parser("viz", parents=[common], help="pictures (BEV, PCL curves, overlay) and a rerun recording of a run")
    s.add_argument("run", type=Path)
    s.add_argument("--seq", type=Path, default=None, help="the sequence (for GT, camera path, overlay)")
    s.add_argument("--out", type=Path, default=None, help="folder for the pictures (default RUN/viz)")
    s.add_argument("--rerun", action="store_true", help="also write RUN/viz/recording.rrd")
    s.add_argument("--no-overlay", action="store_true", help="skip the overlay GIF")
    s.set_defaults(func=cmd_viz)

    s = sub.add_parser("export", parents=[common], help="export a run's map")
    s.add_argument("run", type=Path)
    s.add_argument("--format", choices=["ply", "adt-csv", "json"], required=True)
    s.add_argument("--out", type=Path, default=None, help="output folder (default RUN/export-<format>)")
    s.set_defaults(func=cmd_export)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from egograph.io.paths import allow_outside

    allow_outside(args.allow_outside_paths)
    level = logging.DEBUG if args.verbose else (logging.ERROR if args.quiet else logging.WARNING)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except EgographError as e:
        if args.verbose:
            raise
        print(f"egograph {args.command}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `egograph eval ... | head`: the reader left, nothing to report
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print(f"egograph {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:  # read-only, full, a parent that is a file, a name too long: the path and the OS error
        if args.verbose:
            raise
        print(f"egograph {args.command}: error: {_os_error_line(e, args)}", file=sys.stderr)
        return 2
    except Exception as e:  # a bug: say so in one line unless --verbose
        if args.verbose:
            raise
        print(f"egograph {args.command}: internal error: {type(e).__name__}: {e} (rerun with --verbose for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
