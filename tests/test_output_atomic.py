"""Outputs are never lost or mixed (issue 14): every file is written to a
temp file, checked and renamed; a full disk is an error naming the file and
leaves the old file; a second run or synth into a non-empty --out is refused
unless --overwrite (replaced whole, only when the new one is complete) or
--resume; eval/export/viz refuse an unfinished run; OS errors are one line
naming the path, exit 2."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from egograph.cli import main
from egograph.errors import InputError
from egograph.output.atomic import OutputError, atomic_write_bytes, atomic_write_json, ply_layout, verify_ply
from egograph.output.folders import INCOMPLETE, FolderInUse, run_folder, sequence_folder
from egograph.output.writer import write_points_ply

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "dense.toml"
FAST = ["--config", str(CONFIG), "--set", 'appearance.embedder="histhog"']


def _tree(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` (hidden ones too) with its bytes."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _cli(capsys, *args: str) -> tuple[int, list[str]]:
    rc = main(["-q", *args])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    return rc, err


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    from egograph.synth import generate

    root = tmp_path_factory.mktemp("seq") / "tiny"
    generate("tiny", 1, root, frames=10, size=(64, 64), progress=False)
    return root


@pytest.fixture(scope="module")
def finished(seq, tmp_path_factory) -> Path:
    """A finished run of ``seq`` (copy it before changing it)."""
    out = tmp_path_factory.mktemp("finished") / "run"
    assert main(["-q", "run", str(seq), "--out", str(out), *FAST]) == 0
    return out


def _copy_run(finished: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(finished, dst)
    return dst


# --------------------------------------------------------------------------- the checked helper


def test_enospc_on_fsync_keeps_the_old_file_and_names_it(tmp_path, monkeypatch):
    p = tmp_path / "scene.json"
    p.write_text("old\n")

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OutputError) as e:
        atomic_write_json(p, {"new": 1})
    assert e.value.path == p
    assert str(e.value) == f"{p}: No space left on device (ENOSPC)"
    assert p.read_text() == "old\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["scene.json"]  # no temp file left


def test_enospc_on_write_keeps_the_old_file(tmp_path, monkeypatch):
    """The temp file's writes go to /dev/full: a real ENOSPC from the OS."""
    import builtins

    from egograph.output import atomic

    p = tmp_path / "summary.json"
    p.write_bytes(b"old")
    monkeypatch.setattr(atomic, "open", lambda file, mode, **kw: builtins.open("/dev/full", mode, **kw), raising=False)
    with pytest.raises(OutputError) as e:
        atomic_write_bytes(p, b"new")
    assert str(e.value) == f"{p}: No space left on device (ENOSPC)"
    assert p.read_bytes() == b"old"
    assert [x.name for x in tmp_path.iterdir()] == ["summary.json"]


def test_ply_truncated_by_a_full_disk_is_an_error_and_the_old_ply_stays(tmp_path, monkeypatch):
    """A PLY cut short on disk (what open3d's writer leaves on a full disk while
    saying True; the real thing is in the tmpfs test) is caught by the size
    check: simulate a writer that writes only half of the bytes."""
    import open3d as o3d

    import egograph.output.ply as ply

    target = tmp_path / "objects" / "3.ply"
    pts = np.random.default_rng(0).uniform(-1, 1, (500, 3))
    write_points_ply(target, pts, np.array([0.5, 0.2, 0.1]))
    good = target.read_bytes()
    header_len, counts, rows = ply_layout(target)
    assert counts == {"vertex": 500} and len(good) == header_len + 500 * rows["vertex"]
    assert np.allclose(np.asarray(o3d.io.read_point_cloud(str(target)).points), pts)

    real = ply.ply_bytes
    monkeypatch.setattr(ply, "ply_bytes", lambda p, c: real(p, c)[: len(real(p, c)) // 2])
    with pytest.raises(OutputError) as e:
        write_points_ply(target, pts[:400], np.array([0.5, 0.2, 0.1]))
    assert e.value.path == target and "disk full" in str(e.value)
    assert target.read_bytes() == good
    assert [p.name for p in target.parent.iterdir()] == ["3.ply"]


def test_ply_bytes_are_open3ds_bytes(tmp_path):
    """The numpy PLY writer writes the bytes open3d writes for the same coloured
    cloud (header, doubles, colour rounding), so no run needs open3d."""
    import open3d as o3d

    from egograph.output.ply import id_color, ply_bytes

    rng = np.random.default_rng(3)
    colours = [id_color(i) for i in range(1, 40)] + [np.array([0.3, 0.0, 1.0]), np.array([0.5, 1 / 255, 0.999])]
    for k, c in enumerate(colours):
        pts = rng.normal(size=(int(rng.integers(1, 300)), 3)) * 10.0 ** int(rng.integers(-3, 3))
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        pc.colors = o3d.utility.Vector3dVector(np.tile(c.reshape(1, 3), (len(pts), 1)))
        ref = tmp_path / f"{k}.ply"
        assert o3d.io.write_point_cloud(str(ref), pc, write_ascii=False, compressed=False)
        assert ply_bytes(pts, c) == ref.read_bytes(), (k, c)
        mine = tmp_path / f"{k}-mine.ply"
        write_points_ply(mine, pts, c)
        back = o3d.io.read_point_cloud(str(mine))
        assert np.array_equal(np.asarray(back.points), pts)


def test_verify_ply_counts_rows(tmp_path):
    p = tmp_path / "a.ply"
    write_points_ply(p, np.zeros((7, 3)), np.zeros(3))
    verify_ply({"vertex": 7})(p, p.stat().st_size)
    with pytest.raises(OutputError, match="7 vertex rows, 8 were written"):
        verify_ply({"vertex": 8})(p, p.stat().st_size)


def _writer(tmp_path):
    from egograph.config import Config
    from egograph.output.writer import RunWriter

    return RunWriter(tmp_path / "run", Config(), "s", "online", "egotrack3d")


def _frame(i: int):
    from egograph.observations import FrameResult

    return FrameResult(i, i * 1000, np.eye(4), [], [], [])


def test_tracks_jsonl_on_a_full_disk_names_the_file(tmp_path):
    w = _writer(tmp_path)
    w.write_frame(_frame(0))
    w._tracks.close()
    w._tracks = open("/dev/full", "w")  # the next flush meets a real ENOSPC
    with pytest.raises(OutputError) as e:
        w.write_frame(_frame(1))
    w.close()
    assert str(e.value) == f"{tmp_path / 'run' / 'tracks.jsonl'}: No space left on device (ENOSPC)"
    assert (tmp_path / "run" / INCOMPLETE).is_file()


def test_log_txt_on_a_full_disk_fails_the_run(tmp_path):
    import logging

    w = _writer(tmp_path)
    w._log.file.stream.close()
    w._log.file.stream = open("/dev/full", "w")
    logging.getLogger("egograph.output").info("this line cannot be written")
    with pytest.raises(OutputError) as e:
        w.finish()
    w.close()
    assert str(e.value) == f"{tmp_path / 'run' / 'log.txt'}: No space left on device (ENOSPC)"
    assert (tmp_path / "run" / INCOMPLETE).is_file()  # not marked finished


def test_truncated_png_is_an_error_and_the_old_png_stays(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from egograph.viz.plots import new_figure, save_figure

    p = tmp_path / "bev.png"
    fig, ax = new_figure()
    ax.plot([0, 1], [0, 1])
    save_figure(fig, p)
    good = p.read_bytes()
    real = Figure.savefig

    def half(self, fname, **kw):
        real(self, fname, **kw)
        os.truncate(fname, os.path.getsize(fname) // 2)

    monkeypatch.setattr(Figure, "savefig", half)
    with pytest.raises(OutputError, match="PNG is incomplete"):
        save_figure(fig, p)
    assert p.read_bytes() == good and [x.name for x in tmp_path.iterdir()] == ["bev.png"]


def test_run_fails_naming_the_ply_and_keeps_the_old_run(seq, finished, tmp_path, monkeypatch, capsys):
    import egograph.output.ply as ply

    out = _copy_run(finished, tmp_path)
    before = _tree(out)
    real = ply.ply_bytes
    monkeypatch.setattr(ply, "ply_bytes", lambda p, c: real(p, c)[:100])  # a PLY cut short
    rc, err = _cli(capsys, "run", str(seq), "--out", str(out), "--overwrite", *FAST)
    assert rc == 2
    assert len(err) == 1 and err[0].startswith(f"egograph run: error: {out / 'objects'}/")
    assert ".ply: " in err[0] and "disk full" in err[0]
    assert _tree(out) == before  # the old run, byte for byte
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # the staging folder is gone


# --------------------------------------------------------------------------- the --out rule


def test_second_run_into_the_same_out_is_refused(seq, finished, tmp_path, capsys):
    out = _copy_run(finished, tmp_path)
    before = _tree(out)
    rc, err = _cli(capsys, "run", str(seq), "--out", str(out), *FAST)
    assert rc == 2
    assert err == [f"egograph run: error: {out}: is not empty (an earlier run?); pass --overwrite to replace it "
                   "when the new run finishes, or --resume to continue an unfinished one, or choose another --out"]
    assert _tree(out) == before


def test_overwrite_replaces_the_run_whole(seq, finished, tmp_path, capsys):
    out = _copy_run(finished, tmp_path)
    (out / "metrics.json").write_text("{}\n")  # files of the old run the new one does not write
    (out / "viz").mkdir(exist_ok=True)
    (out / "viz" / "bev.png").write_bytes(b"old picture")
    rc, err = _cli(capsys, "run", str(seq), "--out", str(out), "--overwrite", "--frames", "6", *FAST)
    assert (rc, err) == (0, [])
    assert not (out / "metrics.json").exists() and not (out / "viz").exists()
    assert not (out / INCOMPLETE).exists()
    assert sum(1 for _ in open(out / "tracks.jsonl")) == 6
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_overwrite_killed_midway_leaves_the_old_run(seq, finished, tmp_path, monkeypatch):
    from egograph.output import writer as w
    from egograph.pipeline import run_sequence
    from egograph.config import load_config

    out = _copy_run(finished, tmp_path)
    before = _tree(out)

    def killed(self, *a, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(w.RunWriter, "write_scene", killed)
    cfg = load_config(CONFIG, {"appearance.embedder": "histhog"})
    with pytest.raises(KeyboardInterrupt):
        run_sequence(seq, cfg, out, progress=False, overwrite=True)
    assert _tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_overwrite_never_replaces_a_folder_that_is_not_a_run(seq, tmp_path, capsys):
    other = tmp_path / "photos"
    other.mkdir()
    (other / "holiday.jpg").write_bytes(b"precious")
    rc, err = _cli(capsys, "run", str(seq), "--out", str(other), "--overwrite", *FAST)
    assert rc == 2 and "is not a run folder" in err[0]
    assert (other / "holiday.jpg").read_bytes() == b"precious"
    with pytest.raises(OutputError, match="would hold the input"):
        run_folder(seq.parent, overwrite=True, protect=(seq,))


def test_unfinished_run_is_refused_by_eval_export_viz(seq, finished, tmp_path, capsys):
    out = _copy_run(finished, tmp_path)
    (out / INCOMPLETE).write_text("interrupted\n")
    for args in (["eval", str(seq), str(out)], ["export", str(out), "--format", "json"], ["viz", str(out)]):
        rc, err = _cli(capsys, *args)
        assert rc == 2, args
        assert len(err) == 1 and f"{out}: the run has not finished" in err[0], err
    assert not (out / "metrics.json").exists() and not (out / "export-json").exists() and not (out / "viz").exists()


def test_a_failed_run_is_marked_incomplete(seq, tmp_path, monkeypatch, capsys):
    from egograph.output import writer as w

    def boom(self, *a, **kw):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.out / "scene.json"))

    monkeypatch.setattr(w.RunWriter, "write_scene", boom)
    out = tmp_path / "run"
    rc, err = _cli(capsys, "run", str(seq), "--out", str(out), *FAST)
    assert rc == 2 and err == [f"egograph run: error: {out / 'scene.json'}: No space left on device (ENOSPC)"]
    assert (out / INCOMPLETE).is_file()
    rc, err = _cli(capsys, "eval", str(seq), str(out))
    assert rc == 2 and "has not finished" in err[0]


def test_resume_on_a_finished_run_is_refused(seq, finished, tmp_path, capsys):
    out = _copy_run(finished, tmp_path)
    before = _tree(out)
    rc, err = _cli(capsys, "run", str(seq), "--out", str(out), "--resume", *FAST)
    assert rc == 2 and "holds a finished run: nothing to resume" in err[0]
    assert _tree(out) == before


def test_resume_after_an_interrupted_overwrite(seq, finished, tmp_path, monkeypatch):
    """--overwrite with checkpoints, killed: --resume continues in the
    staging folder and swaps it in at the end; the old run stays until then."""
    from egograph.config import load_config
    from egograph.pipeline import run_sequence
    from egograph.reliability import checkpoint as ckpt

    out = _copy_run(finished, tmp_path)
    before = _tree(out)
    cfg = load_config(CONFIG, {"appearance.embedder": "histhog"})
    real = ckpt.save_checkpoint
    calls = []

    def save_then_die(*a, **kw):
        real(*a, **kw)
        calls.append(1)
        if len(calls) == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(ckpt, "save_checkpoint", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(seq, cfg, out, progress=False, overwrite=True, checkpoint_every=4)
    assert _tree(out) == before
    staged = tmp_path / ".run.egograph-new" / "run"
    assert ckpt.has_checkpoint(staged)
    monkeypatch.setattr(ckpt, "save_checkpoint", real)
    run_sequence(seq, cfg, out, progress=False, resume=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    fresh = tmp_path / "fresh"
    run_sequence(seq, cfg, fresh, progress=False)
    for name in ("tracks.jsonl", "scene.json"):
        assert (out / name).read_bytes() == (fresh / name).read_bytes()


def test_synth_into_a_non_empty_folder(tmp_path, capsys):
    from egograph.io.validate import validate_sequence

    out = tmp_path / "seq"
    args = ["synth", "--preset", "tiny", "--frames", "4", "--size", "48x48", "--out", str(out)]
    assert _cli(capsys, *args) == (0, [])
    before = _tree(out)
    rc, err = _cli(capsys, *args[:-2], "--frames", "3", "--out", str(out))
    assert rc == 2 and err[0].startswith(f"egograph synth: error: {out}: is not empty")
    assert _tree(out) == before
    rc, err = _cli(capsys, "synth", "--preset", "tiny", "--frames", "3", "--size", "48x48", "--out", str(out), "--overwrite")
    assert (rc, err) == (0, [])
    assert not (out / "rgb" / "000003.png").exists()  # no stale frame of the 4-frame sequence
    assert len(list((out / "rgb").iterdir())) == 3
    assert validate_sequence(out, progress=False) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_synth_failure_leaves_nothing(tmp_path, monkeypatch):
    from egograph.synth import generate

    mod = sys.modules["egograph.synth.generate"]

    def boom(*a, **kw):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(mod, "_generate", boom)
    with pytest.raises(OutputError) as e:
        generate("tiny", 0, tmp_path / "s", frames=2, size=(48, 48), progress=False)
    assert e.value.path == tmp_path / "s" and "ENOSPC" in str(e.value)
    assert list(tmp_path.iterdir()) == []


def test_folder_rule_unit(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert run_folder(empty).in_place and run_folder(tmp_path / "new").in_place
    (empty / "x.txt").write_text("x")
    with pytest.raises(FolderInUse):
        run_folder(empty)
    with pytest.raises(FolderInUse):
        sequence_folder(empty)
    with pytest.raises(FolderInUse, match="not a sequence folder"):
        sequence_folder(empty, overwrite=True)
    assert issubclass(FolderInUse, InputError)


# --------------------------------------------------------------------------- OS errors: one line, exit 2


def test_parent_is_a_file(seq, finished, tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    for args in (["run", str(seq), "--out", str(f / "run"), *FAST],
                 ["synth", "--preset", "tiny", "--out", str(f / "seq")],
                 ["export", str(finished), "--format", "json", "--out", str(f / "exp")],
                 ["viz", str(finished), "--out", str(f / "viz")],
                 ["bench", "--out", str(f / "bench")]):
        rc, err = _cli(capsys, *args)
        assert rc == 2, args
        assert len(err) == 1 and str(f) in err[0] and ("ENOTDIR" in err[0] or "not a folder" in err[0]), err


def test_out_is_a_file(seq, tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    rc, err = _cli(capsys, "run", str(seq), "--out", str(f), *FAST)
    assert rc == 2 and err == [f"egograph run: error: {f}: exists and is not a folder (the run output is a folder)"]


def test_name_too_long(seq, finished, tmp_path, capsys):
    long = "x" * 300
    for args in (["run", str(seq), "--out", str(tmp_path / long), *FAST],
                 ["synth", "--preset", "tiny", "--out", str(tmp_path / long)],
                 ["export", str(finished), "--format", "json", "--out", str(tmp_path / long)],
                 ["viz", str(finished), "--out", str(tmp_path / long)],
                 ["bench", "--out", str(tmp_path / long)]):
        rc, err = _cli(capsys, *args)
        assert rc == 2, args
        assert len(err) == 1 and long in err[0] and "ENAMETOOLONG" in err[0], err


def test_temp_names_fit_when_the_final_name_does(tmp_path):
    p = tmp_path / ("y" * 250 + ".json")
    atomic_write_json(p, {"a": 1})
    assert p.is_file() and len(list(tmp_path.iterdir())) == 1


def test_read_only_output(finished, seq, tmp_path, monkeypatch, capsys):
    """EROFS when writing metrics.json (root ignores chmod, so the OS error is injected)."""
    import tempfile

    out = _copy_run(finished, tmp_path)
    real = tempfile.mkstemp

    def ro(*a, dir=None, **kw):
        if dir is not None and Path(dir) == out:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(Path(dir) / "x"))
        return real(*a, dir=dir, **kw)

    monkeypatch.setattr(tempfile, "mkstemp", ro)
    rc, err = _cli(capsys, "eval", str(seq), str(out))
    assert rc == 2 and err == [f"egograph eval: error: {out / 'metrics.json'}: Read-only file system (EROFS)"]


# --------------------------------------------------------------------------- a real full disk (tmpfs)

_TMPFS_SCRIPT = textwrap.dedent(
    r"""
    import os, shutil, subprocess, sys
    from pathlib import Path
    import numpy as np
    seq, mnt, finished = map(Path, sys.argv[1:4])
    cli = [sys.executable, "-m", "egograph.cli", "-q"]
    fast = sys.argv[4:]
    # 1. the real open3d on a full disk: it says True and leaves a cut file
    import open3d as o3d
    from egograph.output.writer import write_points_ply
    from egograph.output.atomic import OutputError
    filler = mnt / "filler"
    def fill(leave):
        with open(filler, "ab", buffering=0) as f:
            try:
                while True:
                    f.write(b"\0" * 4096)
            except OSError:
                pass
        os.truncate(filler, os.path.getsize(filler) - leave)
    pts = np.random.default_rng(0).uniform(-1, 1, (20000, 3))
    fill(100_000)  # 100 kB left, the cloud needs ~540 kB
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.colors = o3d.utility.Vector3dVector(np.zeros((20000, 3)))
    print("open3d-says", o3d.io.write_point_cloud(str(mnt / "raw.ply"), pc), os.path.getsize(mnt / "raw.ply"))
    os.unlink(mnt / "raw.ply")
    try:
        write_points_ply(mnt / "checked.ply", pts, np.zeros(3))
        print("checked-wrote")
    except OutputError as e:
        print("checked-error", e)
    print("left", sorted(os.listdir(mnt)))
    os.unlink(filler)
    # 2. a run on the tmpfs, then a rerun with --overwrite once the disk is nearly full
    shutil.copytree(finished, mnt / "run")
    def tree(root):
        return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
    before = tree(mnt / "run")
    tracks = os.path.getsize(mnt / "run" / "tracks.jsonl")
    fill(tracks + 40_000)
    r = subprocess.run(cli + ["run", str(seq), "--out", str(mnt / "run"), "--overwrite"] + fast, capture_output=True, text=True)
    print("rerun-rc", r.returncode)
    print("rerun-err", r.stderr.strip().replace("\n", "|"))  # one line (open3d's RPly lines are silenced)
    print("after", sorted(os.listdir(mnt)))
    print("old-run-kept", tree(mnt / "run") == before)
    """
)


def _tmpfs_available(tmp_path: Path) -> str | None:
    if shutil.which("unshare") is None:
        return "no unshare(1) to mount a private tmpfs"
    d = tmp_path / "probe"
    d.mkdir()
    r = subprocess.run(["unshare", "-rm", "sh", "-c", f"mount -t tmpfs -o size=1m tmpfs {d}"], capture_output=True, text=True)
    return None if r.returncode == 0 else f"cannot mount a tmpfs in a user namespace here: {r.stderr.strip()}"


def test_real_full_disk_on_tmpfs(seq, finished, tmp_path):
    why = _tmpfs_available(tmp_path)
    if why is not None:
        pytest.skip(why)  # the ENOSPC paths are also covered above by injected errors
    size_kb = sum(len(b) for b in _tree(finished).values()) // 1024 + 600
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    script = tmp_path / "full.py"
    script.write_text(_TMPFS_SCRIPT)
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run(
        ["unshare", "-rm", "sh", "-c",
         f'mount -t tmpfs -o size={size_kb}k tmpfs "$1" && shift && exec "$@"', "sh", str(mnt),
         sys.executable, str(script), str(seq), str(mnt), str(finished), *FAST],
        capture_output=True, text=True, timeout=300, env=env, cwd=REPO,
    )
    assert r.returncode == 0, r.stderr
    out = dict(line.split(" ", 1) for line in r.stdout.splitlines() if " " in line)
    assert out["open3d-says"].startswith("True")  # the library's bug this guards against
    assert out["checked-error"].startswith(f"{mnt / 'checked.ply'}: ")
    assert out["left"] == "['filler']"  # no temp file on the full disk
    assert out["rerun-rc"] == "2"
    err = out["rerun-err"]
    assert err.startswith(f"egograph run: error: {mnt / 'run'}/") and ("disk full" in err or "ENOSPC" in err), err
    assert "|" not in err, err
    assert out["after"] == "['filler', 'run']"  # the staging folder is gone
    assert out["old-run-kept"] == "True"  # byte for byte


def test_out_dot_fills_the_working_folder_and_never_replaces_it(tmp_path, monkeypatch, capsys):
    here = tmp_path / "here"
    here.mkdir()
    inode = here.stat().st_ino
    monkeypatch.chdir(here)
    args = ["synth", "--preset", "tiny", "--frames", "2", "--size", "48x48", "--out", "."]
    assert _cli(capsys, *args) == (0, [])
    assert here.stat().st_ino == inode and (here / "meta.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["here"]
    rc, err = _cli(capsys, *args, "--overwrite")
    assert rc == 2 and err == ["egograph synth: error: .: is the current folder (or holds it): "
                               "--overwrite cannot replace it; choose another --out"]


def test_id_color_is_matplotlibs_hsv_to_rgb():
    import matplotlib.colors as mcolors

    from egograph.output.writer import id_color

    ids = np.arange(-500, 50000, dtype=np.int64)
    h = np.mod(ids * 0.61803398875 + 0.13, 1.0)
    want = mcolors.hsv_to_rgb(np.stack([h, np.full_like(h, 0.75), np.full_like(h, 0.92)], axis=-1))
    assert np.array_equal(id_color(ids), want)
    assert id_color(7).shape == (3,) and np.array_equal(id_color(7), want[507])
