"""What the rig's commands share, checked through every command that uses it (issue 13
review: near-copies folded into one function each, so that a fix reaches all of them):

- the ``--out`` check (:func:`rig.output.check_out`): an input as ``--out`` is refused in
  one message form by track, predict, compensate, frame and export, a hard link to it
  too;
- the atomic CSV writer (:func:`rig.output.write_csv`): every CSV saver leaves the
  previous file whole and no temporary when the write fails part-way, and says so in
  one DataError naming the file (a full disk was a traceback);
- the calibration check (:func:`rig.calibrated.require_calibrated`): a nominal robot as
  ``--robot`` is refused the same way by compensate, frame and validate, and with the
  calibrated file as ``--nominal`` the message asks whether the two were swapped;
- ``dialcal track`` registered by :func:`rig.track.add_parser` like every other module's
  command, its help unchanged.
"""

from __future__ import annotations

import argparse
import csv
import errno
import json
import os
import stat
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calib.errors import DataError
from calib.model import Compensation
from calib.report import _temporary_name
from calib.robot import load_robot, save_robot
from calib.samples import Samples
from calib.validation import Cube, Program
from rig.cli import COMMAND_MODULES, build_parser, main
from rig.output import write_csv, write_out
from rig.track import Tracked, save_tracked
from rig.validate import Verification, save_program, save_verification
from tests.conftest import ROBOT

ROOT = Path(__file__).resolve().parents[2]
RIG = ROOT / "configs" / "rigs" / "twin.yaml"
Q = [f"q{i + 1}_deg" for i in range(6)]


def _files(tmp: Path) -> dict[str, Path]:
    """A nominal robot, its calibration (the nominal with a calibration: block), a
    joints CSV and a points CSV for frame."""
    cal = tmp / "cal.yaml"
    save_robot(load_robot(ROBOT), cal, calibration={"method": "lm"})
    joints = tmp / "j.csv"
    joints.write_text("sample_id," + ",".join(Q) + "\np0,0,10,20,0,30,0\n")
    points = tmp / "f.csv"
    points.write_text("sample_id," + ",".join(Q) + ",x_mm,y_mm,z_mm\n"
                      "r0,0,10,20,0,30,0,0,0,0\n")
    return {"nominal": ROBOT, "cal": cal, "joints": joints, "points": points}


def _one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# command -> (argv without --out, given the files; the flag and file used as --out)
OUT_CASES: dict[str, Callable[[dict[str, Path]], tuple[list[str], str, Path]]] = {
    "track": lambda f: (["track", "--rig", str(RIG), "--joints", str(f["joints"])],
                        "--joints", f["joints"]),
    "predict": lambda f: (["predict", "--robot", str(f["nominal"]), "--joints",
                           str(f["joints"])], "--joints", f["joints"]),
    "compensate": lambda f: (["compensate", "--robot", str(f["cal"]), "--nominal",
                              str(f["nominal"]), "--joints", str(f["joints"])],
                             "--joints", f["joints"]),
    "frame": lambda f: (["frame", "--robot", str(f["cal"]), "--points", str(f["points"])],
                        "--points", f["points"]),
    "export": lambda f: (["export", "--robot", str(f["cal"]), "--format", "json"],
                         "--robot", f["cal"]),
}


@pytest.mark.parametrize("link", [False, True], ids=["same-path", "hard-link"])
@pytest.mark.parametrize("command", sorted(OUT_CASES))
def test_an_input_as_out_is_refused_the_same_way_by_every_command(
        command: str, link: bool, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """One message form, the input named by its flag; a hard link to the input is the
    input too (track, predict, compensate and frame compared resolved paths only, and
    each command worded it its own way). With --overwrite, so that 'exists' does not
    answer first; the input is left as it was."""
    argv, flag, given = OUT_CASES[command](_files(tmp_path))
    before = given.read_bytes()
    out = given
    if link:
        out = tmp_path / "link"
        os.link(given, out)
    line = _one_line_exit_2(capsys, [*argv, "--out", str(out), "--overwrite"])
    assert line == (f"dialcal: error: --out {out}: is an input ({flag} {given}); choose "
                    "another output")
    assert given.read_bytes() == before


def _refused_and_nothing_written(capsys: pytest.CaptureFixture[str], command: str,
                                 tmp_path: Path, out: str, *extra: str) -> str:
    """The one line ``command`` prints for ``--out out``; the folder as it was before."""
    argv, _, _ = OUT_CASES[command](_files(tmp_path))
    before = sorted(p.name for p in tmp_path.iterdir())
    line = _one_line_exit_2(capsys, [*argv, "--out", out, *extra])
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    return line


@pytest.mark.parametrize("command", sorted(OUT_CASES))
def test_an_out_name_longer_than_the_file_system_allows_is_refused_by_every_command(
        command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Hostile-test D7: a 304-byte file name was an OSError (ENAMETOOLONG) traceback out
    of check_out's ``is_dir``; now one line naming --out and the limit, before any work."""
    out = str(tmp_path / ("a" * 300 + ".csv"))
    line = _refused_and_nothing_written(capsys, command, tmp_path, out)
    assert line == (f"dialcal: error: --out {out}: expected names of at most 255 bytes, "
                    "got one of 304")


@pytest.mark.parametrize("as_input", [False, True], ids=["out", "input"])
@pytest.mark.parametrize("command", sorted(OUT_CASES))
def test_a_symlink_loop_as_out_or_input_is_refused_by_every_command(
        command: str, as_input: bool, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Hostile-test D8: ``ln -s loop.csv loop.csv`` as --out, or as an input, was a
    RuntimeError ('Symlink loop') traceback out of the input comparison (``resolve``);
    now one line naming the flag."""
    argv, flag, given = OUT_CASES[command](_files(tmp_path))
    loop = tmp_path / "loop.csv"
    loop.symlink_to(loop.name)
    out = str(tmp_path / "o.csv")
    if as_input:
        argv = [str(loop) if a == str(given) else a for a in argv]
    else:
        flag, out = "--out", str(loop)
    rc_line = _one_line_exit_2(capsys, [*argv, "--out", out, "--overwrite"])
    assert rc_line == (f"dialcal: error: {flag} {loop}: is a loop of symbolic links (it "
                       "never reaches a file)")
    assert loop.is_symlink() and not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("command", sorted(OUT_CASES))
def test_an_out_that_is_not_a_regular_file_is_refused_even_with_overwrite(
        command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Hostile-test D16: --overwrite replaced a FIFO (as root, ``--out /dev/null`` would
    have replaced /dev/null) with a regular file; anything that exists and is not a
    regular file (a FIFO here, not a device node) is refused and left as it was."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    line = _refused_and_nothing_written(capsys, command, tmp_path, str(fifo), "--overwrite")
    assert line.startswith(f"dialcal: error: --out {fifo}: is a named pipe (FIFO), not a "
                           "regular file; give the "), line
    assert stat.S_ISFIFO(fifo.lstat().st_mode)


def test_a_writer_refuses_to_replace_what_is_not_a_regular_file(tmp_path: Path) -> None:
    """D16 for the files a command writes into its folder (validate's CSV and JSON),
    which no --out check sees: the writers refuse a FIFO too and leave it."""
    fifo = tmp_path / "validation.json"
    os.mkfifo(fifo)
    for write in (lambda: write_out(fifo, "{}\n"), lambda: write_csv(fifo, ["a"], [[1]])):
        with pytest.raises(DataError, match=f"^--out {fifo}: is a named pipe \\(FIFO\\), "
                                            "not a regular file"):
            write()
        assert stat.S_ISFIFO(fifo.lstat().st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["validation.json"]


@pytest.mark.parametrize("command", sorted(OUT_CASES))
def test_an_out_ending_in_a_slash_is_refused_by_every_command(
        command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Hostile-test D19: ``--out dir/`` (no such folder) was written as a file named
    ``dir``; a trailing '/' names a folder, so it is refused before any work."""
    out = str(tmp_path / "dir") + "/"
    line = _refused_and_nothing_written(capsys, command, tmp_path, out)
    assert line == f"dialcal: error: --out {out}: expected a file name, not a folder"


def test_a_legal_250_byte_out_name_is_written(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """Hostile-test D17: a 250-byte name (legal: at most 255) was refused after the work
    because the temporary ``.NAME.PID.part`` beside it was longer than 255 bytes. Both
    writers and a command (export) now write it, and leave no temporary."""
    name = "n" * 246 + ".csv"
    write_out(tmp_path / name, "text\n")
    assert (tmp_path / name).read_text() == "text\n"
    write_csv(tmp_path / name, ["a"], [[1]])
    assert (tmp_path / name).read_text() == "a\n1\n"
    f = _files(tmp_path)
    json_out = tmp_path / ("j" * 245 + ".json")
    assert main(["export", "--robot", str(f["cal"]), "--format", "json", "--out",
                 str(json_out)]) == 0, capsys.readouterr().err
    assert json.loads(json_out.read_text())
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [name, json_out.name, "cal.yaml", "f.csv", "j.csv"])
    # 254-byte names of 2-byte letters, cut inside a letter, are written too; two names
    # alike in their first 253 bytes have apart temporaries; a short name's is as before
    wide = ["x" + "\u00e9" * 126 + end for end in "ab"]
    write_out(tmp_path / wide[0], "text\n")
    assert (tmp_path / wide[0]).read_text() == "text\n"
    temporaries = [_temporary_name(w) for w in wide]
    assert temporaries[0] != temporaries[1]
    assert all(len(os.fsencode(t)) <= 123 for t in temporaries)
    assert _temporary_name("T.csv") == f".T.csv.{os.getpid()}.part"


class _FullDisk:
    """A csv.writer whose third row fails as on a full disk."""

    def __init__(self, handle: Any, *args: Any, **kwargs: Any) -> None:
        self.inner = _REAL_WRITER(handle, *args, **kwargs)
        self.rows = 0

    def writerow(self, row: Sequence[Any]) -> Any:
        self.rows += 1
        if self.rows == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        return self.inner.writerow(row)

    def writerows(self, rows: Iterable[Sequence[Any]]) -> None:
        for row in rows:
            self.writerow(row)


_REAL_WRITER = csv.writer


def _program(m: int = 4) -> Program:
    comp = Compensation(q=np.full((m, 6), 0.1), position_residual=np.full(m, 1e-9),
                        rotation_residual=np.full(m, 1e-9), reached=np.ones(m, dtype=bool),
                        within_limits=np.ones(m, dtype=bool))
    cube = Cube(centre=np.zeros(3), side=0.1, rotation=np.eye(3), positions=np.zeros((5, 3)),
                q=np.zeros((5, 6)))
    return Program(sample_id=np.array([f"p{k}" for k in range(m)]),
                   q_nominal=np.zeros((m, 6)), target=np.tile(np.eye(4), (m, 1, 1)),
                   compensation=comp, cube=cube, cycles=0)


def _verification(n: int = 4) -> Verification:
    s = Samples(sample_id=np.array([f"v{k}" for k in range(n)]),
                face=np.array(["plate"] * n), q=np.zeros((n, 6)), reading=np.full(n, 1e-3))
    return Verification(samples=s, predicted=np.ones(n), error=np.zeros(n),
                        tolerance=np.ones(n))


def _tracked(n: int = 4) -> Tracked:
    return Tracked(np.array([f"t{k}" for k in range(n)]), np.zeros((n, 6)),
                   np.zeros((n, 3)), np.zeros((n, 3)), np.tile([1.0, 0, 0, 0], (n, 1)))


SAVERS: dict[str, Callable[[Path], None]] = {
    "track T.csv": lambda p: save_tracked(_tracked(), p),
    "validate nominal program": lambda p: save_program(_program(), p, compensated=False),
    "validate compensated program": lambda p: save_program(_program(), p, compensated=True),
    "validate verification.csv": lambda p: save_verification(_verification(), p),
}


@pytest.mark.parametrize("saver", sorted(SAVERS))
def test_a_csv_saver_that_fails_part_way_keeps_the_old_file_and_says_so(
        saver: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The disk fills up at the third row: a DataError naming the file (it was a bare
    OSError, a traceback out of ``dialcal validate``), the previous file byte for byte,
    no temporary left; and written whole when the disk has room."""
    path = tmp_path / "out.csv"
    path.write_text("previous\n")
    monkeypatch.setattr(csv, "writer", _FullDisk)
    with pytest.raises(DataError, match=f"{path}: cannot write it \\(No space left"):
        SAVERS[saver](path)
    assert path.read_text() == "previous\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]
    monkeypatch.setattr(csv, "writer", _REAL_WRITER)
    SAVERS[saver](path)
    rows = list(csv.reader(path.open(newline="")))
    assert rows[0][0] == "sample_id" and len(rows) == 5, rows


CALIBRATED_CASES: dict[str, Callable[[dict[str, Path], Path, Path], list[str]]] = {
    "compensate": lambda f, robot, nominal: [
        "compensate", "--robot", str(robot), "--nominal", str(nominal), "--joints",
        str(f["joints"]), "--out", str(f["joints"].parent / "o.csv")],
    "validate": lambda f, robot, nominal: [
        "validate", "--rig", str(RIG), "--robot", str(robot), "--nominal", str(nominal),
        "--out", str(f["joints"].parent / "o")],
    "frame": lambda f, robot, nominal: [
        "frame", "--robot", str(robot), "--points", str(f["points"]), "--out",
        str(f["joints"].parent / "o.yaml")],
}


@pytest.mark.parametrize("command", sorted(CALIBRATED_CASES))
def test_a_nominal_robot_is_refused_the_same_way_by_every_command_that_takes_a_calibration(
        command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One message, the command named; with the calibration given as --nominal (the two
    swapped) the question whether they were swapped (compensate had it, validate said
    neither which flag nor what to do). Nothing is written."""
    f = _files(tmp_path)
    argv = CALIBRATED_CASES[command]
    want = (f"dialcal: error: --robot {ROBOT}: no calibration: block, so not a calibrated "
            f"robot ({command} takes as --robot the robot_calibrated.yaml a fit writes, "
            "dialcal calibrate or compare)")
    assert _one_line_exit_2(capsys, argv(f, ROBOT, ROBOT)) == want
    if command != "frame":          # frame takes no --nominal
        swapped = _one_line_exit_2(capsys, argv(f, ROBOT, f["cal"]))
        assert swapped == f"{want} (--nominal has one: are --robot and --nominal swapped?)"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.yaml", "f.csv", "j.csv"]


def _subcommand_help(parser: argparse.ArgumentParser, name: str) -> str:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return str(sub.choices[name].format_help())


def test_track_is_registered_by_its_own_module_with_the_same_help(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``dialcal track`` is added by :func:`rig.track.add_parser` (listed in
    COMMAND_MODULES) like predict, compensate, validate, export and frame, no longer by
    rig/cli.py itself; its options and help lines are those of before."""
    import rig.track

    monkeypatch.setenv("COLUMNS", "100")
    assert "rig.track" in COMMAND_MODULES
    alone = argparse.ArgumentParser(prog="dialcal")
    rig.track.add_parser(alone.add_subparsers(dest="command"))
    text = _subcommand_help(alone, "track")
    assert text == _subcommand_help(build_parser(), "track")
    for line in ("usage: dialcal track [-h] --rig RIG --joints JOINTS --out OUT [--overwrite]",
                 "--rig RIG        rig YAML with a twin: key",
                 "--joints JOINTS  CSV with sample_id,q1_deg..q6_deg (other columns ignored)",
                 "--out OUT        T.csv to write (true_robot.yaml, true_faces.yaml beside it)",
                 "--overwrite      replace an existing T.csv and the truth files beside it "
                 "(as one set)"):
        assert line in text, (line, text)
    args = build_parser().parse_args(["track", "--rig", "r", "--joints", "j", "--out", "o"])
    assert args.func is rig.track.cmd_track


def test_a_refused_write_leaves_no_new_empty_folders(tmp_path: Path) -> None:
    """The folders a writer or an output folder made for a run that then failed are
    removed again (deepest first, only while empty): a refused command leaves nothing
    behind (a hostile test: `validate --out new/a/b` refused left `new/a`)."""
    from rig.output import output_folder, write_csv

    def rows() -> Iterator[list[object]]:
        yield [1]
        raise RuntimeError("a row that cannot be made")

    with pytest.raises(RuntimeError):
        write_csv(tmp_path / "new" / "a" / "x.csv", ["n"], rows())
    assert not (tmp_path / "new").exists()
    with pytest.raises(RuntimeError), output_folder(tmp_path / "fresh" / "a" / "b"):
        raise RuntimeError("refused")
    assert not (tmp_path / "fresh").exists()
    # a folder that was there, or one the run put a file in, stays
    (tmp_path / "kept").mkdir()
    with pytest.raises(RuntimeError), output_folder(tmp_path / "kept" / "b") as out:
        (out / "partial.json").write_text("{}")
        raise RuntimeError("refused after writing")
    assert (tmp_path / "kept" / "b" / "partial.json").exists()
