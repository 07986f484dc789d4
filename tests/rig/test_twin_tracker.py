"""Issue 12 item 2: ``scripts/twin_tracker.py --rig RIG.yaml --joints J.csv --out T.csv``
(= ``dialcal track``): the twin's physical stylus at the joints of a CSV, its truth
files beside the output, bad input refused in one line with exit 2."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calib.kinematics import stylus
from calib.poses import workspace_poses
from calib.robot import load_robot
from calib.samples import load_poses
from rig.cli import main
from rig.track import BALL_COLUMNS, TRACK_COLUMNS

ROOT = Path(__file__).resolve().parents[2]


def _rig(tmp: Path, profile: str) -> Path:
    text = (ROOT / "configs" / "rigs" / "twin.yaml").read_text()
    rig = tmp / "rig.yaml"
    rig.write_text(text.replace("configs/twins/default.yaml", f"configs/twins/{profile}.yaml"))
    return rig


def _joints(path: Path, q_deg: np.ndarray, header: str | None = None) -> Path:
    rows = [header or "sample_id," + ",".join(f"q{i + 1}_deg" for i in range(6))]
    rows += [f"p{k:03d}," + ",".join(f"{v:.9f}" for v in q) for k, q in enumerate(q_deg)]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_the_script_tracks_the_geometric_only_twin_at_its_dh_model(tmp_path: Path) -> None:
    """Through the script in a subprocess: T.csv repeats ids and joints, adds the ball
    centre (mm) and the flange pose; on the geometric-only profile the positions are the
    D-H forward kinematics of the true_robot.yaml written beside it, to <= 1 um."""
    q = np.degrees(workspace_poses(load_robot(ROOT / "configs/robots/hsr_jr680.yaml"), 50,
                                   seed=2))
    joints = _joints(tmp_path / "J.csv", q)
    out = tmp_path / "o" / "T.csv"
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "twin_tracker.py"), "--rig",
                          str(_rig(tmp_path, "geometric-only")), "--joints", str(joints),
                          "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    t = load_poses(out, values=TRACK_COLUMNS, what="tracker")
    assert list(t.sample_id) == [f"p{k:03d}" for k in range(50)]
    assert np.allclose(np.degrees(t.q), q, atol=1e-8)
    truth = load_robot(out.parent / "true_robot.yaml")
    assert (out.parent / "true_faces.yaml").exists()
    geo = stylus(truth.kin_vector(), t.q, np.zeros(len(t)))
    ball = t.values[:, :len(BALL_COLUMNS)] / 1e3
    assert np.max(np.linalg.norm(ball - geo, axis=1)) <= 1e-6
    assert np.allclose(np.linalg.norm(t.values[:, 6:10], axis=1), 1.0, atol=1e-9)


def test_on_the_default_twin_the_tracker_sees_the_sag(tmp_path: Path) -> None:
    """The default profile's arm sags: the tracked ball differs from the truth's D-H
    model by 0.1-0.2 mm RMS over workspace poses (what the report's geometric 'true
    error' could not see)."""
    q = np.degrees(workspace_poses(load_robot(ROOT / "configs/robots/hsr_jr680.yaml"), 50,
                                   seed=2))
    out = tmp_path / "T.csv"
    assert main(["track", "--rig", str(_rig(tmp_path, "default")), "--joints",
                 str(_joints(tmp_path / "J.csv", q)), "--out", str(out)]) == 0
    t = load_poses(out, values=BALL_COLUMNS)
    geo = stylus(load_robot(tmp_path / "true_robot.yaml").kin_vector(), t.q, np.zeros(len(t)))
    sag = np.linalg.norm(t.values / 1e3 - geo, axis=1)
    assert 0.08e-3 < np.sqrt(np.mean(sag ** 2)) < 0.25e-3


@pytest.mark.parametrize(("edit", "expected"), [
    (lambda rows: [rows[0].replace(",q6_deg", "")] + [r.rsplit(",", 1)[0] for r in rows[1:]],
     "J.csv line 1: missing column(s) q6_deg"),
    (lambda rows: [*rows[:2], rows[2].replace("p001,0.000000000", "p001,nan"), *rows[3:]],
     "J.csv line 3, column q1_deg: expected a finite number, got 'nan'"),
    (lambda rows: [*rows[:3], "p002,0,95,0,0,0,0"],
     "J.csv line 4, column q2_deg: 95 deg is outside the joint limit [-120, 90] deg"),
    (lambda rows: [*rows, "p001,0,0,0,0,0,0"],
     "J.csv line 5, column sample_id: 'p001' appears more than once (first on line 3)"),
])
def test_bad_joints_are_one_line_naming_file_line_and_column(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        edit: Callable[[list[str]], list[str]], expected: str) -> None:
    """A missing column, a NaN, a joint outside its limit, a repeated id: one line on
    stderr naming the file, line and column, exit 2, no T.csv written."""
    joints = _joints(tmp_path / "J.csv", np.zeros((3, 6)))
    joints.write_text("\n".join(edit(joints.read_text().splitlines())) + "\n")
    out = tmp_path / "T.csv"
    assert main(["track", "--rig", str(_rig(tmp_path, "default")), "--joints", str(joints),
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err, err
    assert not out.exists()


def test_a_rig_without_a_twin_is_refused(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    joints = _joints(tmp_path / "J.csv", np.zeros((1, 6)))
    assert main(["track", "--rig", str(ROOT / "configs/rigs/emulated.yaml"), "--joints",
                 str(joints), "--out", str(tmp_path / "T.csv")]) == 2
    assert "twin: the tracker needs a rig with a twin: key" in capsys.readouterr().err


@pytest.mark.parametrize("case", ["directory", "rig", "joints", "truth-file", "existing"])
def test_an_out_that_would_destroy_a_file_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    """Hostile-test defects: --out naming the rig file or a recorded samples file was
    replaced by T.csv (exit 0), a directory was a traceback, true_robot.yaml as --out was
    overwritten by the side file. Each is refused in one line, exit 2, before anything
    is written; the file it named keeps its bytes."""
    rig = _rig(tmp_path, "default")
    joints = _joints(tmp_path / "J.csv", np.zeros((2, 6)))
    kept = tmp_path / "kept.csv"
    kept.write_text("sample_id,face\nt0,plate\n")
    out = {"directory": tmp_path, "rig": rig, "joints": joints,
           "truth-file": tmp_path / "true_robot.yaml", "existing": kept}[case]
    before = None if out.is_dir() or not out.exists() else out.read_bytes()
    assert main(["track", "--rig", str(rig), "--joints", str(joints), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--out {out}" in err, err
    if before is not None:
        assert out.read_bytes() == before
    assert not (tmp_path / "true_faces.yaml").exists()


def test_overwrite_replaces_an_existing_track(tmp_path: Path) -> None:
    rig = _rig(tmp_path, "default")
    joints = _joints(tmp_path / "J.csv", np.zeros((2, 6)))
    out = tmp_path / "T.csv"
    out.write_text("old\n")
    assert main(["track", "--rig", str(rig), "--joints", str(joints), "--out", str(out),
                 "--overwrite"]) == 0
    assert out.read_text().startswith("sample_id,")


def test_sigterm_mid_write_leaves_the_old_file_and_no_temporary(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Hostile-test defect: a SIGTERM while T.csv was being written killed the process
    with its 1.5 MB `.T.csv.<pid>.part` left behind (the old T.csv was whole: the rename
    is atomic). Every dialcal command now unwinds on SIGTERM like on Ctrl-C: exit 143,
    the previous file byte for byte, no temporary. The signal arrives after the new
    T.csv is written to its temporary, just before the rename."""
    import os
    import signal

    import calib.report

    rig_file = _rig(tmp_path, "default")
    joints = _joints(tmp_path / "J.csv", np.zeros((3, 6)))
    out = tmp_path / "T.csv"
    out.write_text("previous\n")
    real_replace = os.replace

    def signalled_replace(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        if Path(dst) == out:
            os.kill(os.getpid(), signal.SIGTERM)
        real_replace(src, dst)

    monkeypatch.setattr(calib.report.os, "replace", signalled_replace)
    assert main(["track", "--rig", str(rig_file), "--joints", str(joints), "--out", str(out),
                 "--overwrite"]) == 143
    assert out.read_text() == "previous\n"
    assert not list(tmp_path.glob(".T.csv.*.part"))


@pytest.mark.parametrize("case", ["rig-names-it", "hard-link", "exists", "joints"])
def test_the_truth_files_beside_out_are_never_an_input_nor_replaced_unasked(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    """Hostile-test defect D1: track wrote true_robot.yaml / true_faces.yaml beside --out
    whatever was there: a rig whose twin robot: is true_robot.yaml in that folder had its
    nominal file replaced by the truth, and an earlier run's truth went without
    --overwrite. An input there is refused even with --overwrite, an existing truth
    file without it: one line naming it, exit 2, the file's bytes kept, no T.csv."""
    nominal = (ROOT / "configs/robots/hsr_jr680_compliant.yaml").read_bytes()
    joints = _joints(tmp_path / "J.csv", np.zeros((2, 6)))
    rig = _rig(tmp_path, "default")
    extra: list[str] = ["--overwrite"]
    if case == "rig-names-it":       # the rig's twin robot: is true_robot.yaml beside --out
        kept = tmp_path / "true_robot.yaml"
        kept.write_bytes(nominal)
        rig.write_text(rig.read_text().replace("configs/robots/hsr_jr680_compliant.yaml",
                                               "true_robot.yaml"))
        words = ["true_robot.yaml", "is an input", "twin.robot"]
    elif case == "hard-link":        # the same file under another name
        mine = tmp_path / "my_robot.yaml"
        mine.write_bytes(nominal)
        rig.write_text(rig.read_text().replace("configs/robots/hsr_jr680_compliant.yaml",
                                               "my_robot.yaml"))
        kept = tmp_path / "true_faces.yaml"
        os.link(mine, kept)
        words = ["true_faces.yaml", "is an input", "twin.robot"]
    elif case == "joints":           # --joints named true_faces.yaml
        kept = tmp_path / "true_faces.yaml"
        joints = Path(shutil.copy(joints, kept))
        words = ["true_faces.yaml", "is an input", "--joints"]
    else:                            # an earlier run's truth, no --overwrite
        kept = tmp_path / "true_faces.yaml"
        kept.write_text("recorded\n")
        extra = []
        words = ["true_faces.yaml", "exists", "--overwrite"]
    before = kept.read_bytes()
    out = tmp_path / "T.csv"
    assert main(["track", "--rig", str(rig), "--joints", str(joints), "--out", str(out),
                 *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("dialcal: error: --out "), err
    for w in words:
        assert w in err, (w, err)
    assert kept.read_bytes() == before
    assert not out.exists()


@pytest.mark.parametrize("case", ["directory", "fifo", "link-loop", "full-disk"])
def test_track_writes_its_three_files_whole_or_not_at_all(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        case: str) -> None:
    """Hostile-test defect D2: a folder named true_robot.yaml beside --out was an
    IsADirectoryError traceback after T.csv had been written, and the truth files were
    written in place (a failure part-way left a new T.csv beside the previous truth, or
    a truncated file). The folder is refused before any work; a disk that fills while the
    truth is written is one line, exit 2, with the previous T.csv and truth files byte
    for byte and no temporary left. A FIFO or a loop of links where a truth file goes is
    refused too."""
    import sim.truth

    rig = _rig(tmp_path, "default")
    joints = _joints(tmp_path / "J.csv", np.zeros((2, 6)))
    out = tmp_path / "T.csv"
    extra: list[str] = []
    if case == "directory":
        (tmp_path / "true_robot.yaml").mkdir()
        words = ["true_robot.yaml", "is a directory"]
    elif case == "fifo":           # never replaced by a regular file, --overwrite or not
        os.mkfifo(tmp_path / "true_faces.yaml")
        extra = ["--overwrite"]
        words = ["true_faces.yaml", "not a regular file"]
    elif case == "link-loop":      # Path.resolve raised RuntimeError on such a loop
        os.symlink(tmp_path / "true_faces.yaml", tmp_path / "true_faces.yaml")
        words = ["true_faces.yaml", "cannot be used"]
    else:
        for p in (out, tmp_path / "true_robot.yaml", tmp_path / "true_faces.yaml"):
            p.write_text("previous\n")
        real = sim.truth.save_robot

        def full_disk(*args: Any, **kwargs: Any) -> None:
            real(*args, **kwargs)
            raise OSError(28, "No space left on device")

        monkeypatch.setattr(sim.truth, "save_robot", full_disk)
        extra = ["--overwrite"]
        words = ["No space left on device", str(tmp_path)]
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert main(["track", "--rig", str(rig), "--joints", str(joints), "--out", str(out),
                 *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("dialcal: error: --out "), err
    for w in words:
        assert w in err, (w, err)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
