"""Bad input: one line naming file, row or key; exit status 2; no traceback."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from rig.cli import main
from tests.conftest import GAUGES, ROBOT, ROOT

EXAMPLE = ROOT / "examples" / "plate_block_angles" / "samples.csv"
GAUGE = GAUGES / "plate_block_angles.yaml"


def _run(capsys: pytest.CaptureFixture[str], *, robot: Path = ROBOT, gauge: Path = GAUGE,
         samples: Path = EXAMPLE, out: Path) -> str:
    code = main(["calibrate", "--robot", str(robot), "--gauge", str(gauge),
                 "--samples", str(samples), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert not (out / "report.json").exists()
    return lines[0]


def _edit_csv(tmp_path: Path, edit: Callable[[list[str]], list[str]]) -> Path:
    rows = EXAMPLE.read_text().splitlines()
    rows = edit(rows)
    path = tmp_path / "samples.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def test_nan_in_csv_names_line_and_column(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    def edit(rows: list[str]) -> list[str]:
        cells = rows[5].split(",")
        cells[4] = "nan"
        rows[5] = ",".join(cells)
        return rows

    msg = _run(capsys, samples=_edit_csv(tmp_path, edit), out=tmp_path / "o")
    assert "samples.csv line 6, column q3_deg" in msg and "finite" in msg


def test_missing_column(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def edit(rows: list[str]) -> list[str]:
        return [",".join(r.split(",")[:-2] + r.split(",")[-1:]) for r in rows]  # drop reading

    samples = _edit_csv(tmp_path, edit)
    msg = _run(capsys, samples=samples, out=tmp_path / "o")
    # README: "one line naming the file, line or key": the file and its header line
    assert f"{samples} line 1: missing column(s) reading_mm" in msg, msg


def test_wrong_unit_column(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def edit(rows: list[str]) -> list[str]:
        rows[0] = rows[0].replace("q2_deg", "q2_rad")
        return rows

    msg = _run(capsys, samples=_edit_csv(tmp_path, edit), out=tmp_path / "o")
    assert "q2_rad" in msg and "radians" in msg and "q2_deg" in msg


def test_wrong_unit_key_in_robot_yaml(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    robot = tmp_path / "robot.yaml"
    robot.write_text(ROBOT.read_text().replace("a_mm: 900.32123", "a_m: 0.90032123"))
    msg = _run(capsys, robot=robot, out=tmp_path / "o")
    assert "robot.yaml" in msg and "joints[1]" in msg and "'a_m'" in msg and "a_mm" in msg


def test_unknown_face_id(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def edit(rows: list[str]) -> list[str]:
        rows[3] = rows[3].replace(",angle_a,", ",angle_z,").replace(",plate,", ",angle_z,") \
            .replace(",angle_b,", ",angle_z,").replace(",block_top,", ",angle_z,")
        return rows

    samples = _edit_csv(tmp_path, edit)
    msg = _run(capsys, samples=samples, out=tmp_path / "o")
    # the file, the line and column of the bad id (row 4: the header is line 1), the id
    assert f"{samples} line 4, column face: sample s0002: unknown face 'angle_z'" in msg, msg
    assert "plate_block_angles has" in msg


def test_fewer_touches_than_identifiable_parameters(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    def edit(rows: list[str]) -> list[str]:
        return rows[:21]

    samples = _edit_csv(tmp_path, edit)
    msg = _run(capsys, samples=samples, out=tmp_path / "o")
    assert f"{samples}: " in msg and "touches cannot identify" in msg
    # compare refuses them the same way, naming the file
    assert main(["compare", "--robot", str(ROBOT), "--gauge", str(GAUGE), "--samples",
                 str(samples), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{samples}: " in err[0] and "cannot identify" in err[0], err


def test_yaml_that_is_not_a_robot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    msg = _run(capsys, robot=GAUGE, out=tmp_path / "o")
    assert "plate_block_angles.yaml" in msg and "gauge file" in msg
    other = tmp_path / "list.yaml"
    other.write_text("- 1\n- 2\n")
    msg = _run(capsys, robot=other, out=tmp_path / "o")
    assert "list.yaml" in msg and "expected a robot" in msg


def test_garbled_yaml_names_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "gauge.yaml"
    shutil.copy(GAUGE, bad)
    bad.write_text(bad.read_text() + "faces: [oops\n")
    msg = _run(capsys, gauge=bad, out=tmp_path / "o")
    assert "gauge.yaml line" in msg and "not valid YAML" in msg


def test_inconsistent_parallel_pair_is_refused(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "gauge.yaml"
    bad.write_text(GAUGE.read_text().replace("separation_mm: 100", "separation_mm: -100"))
    msg = _run(capsys, gauge=bad, out=tmp_path / "o")
    assert "constraints[0]" in msg and "separation_mm" in msg


def test_a_touch_id_with_a_line_break_is_one_line_naming_where_it_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """samples.csv (calibrate's loader) refuses a quoted sample_id holding a line break,
    as the pose and joint tables do: every message names a touch by its id, on one
    line. The error is one line, at the line the record starts, the id as written."""
    rows = EXAMPLE.read_text().splitlines()
    first = rows[1].split(",")
    rows[1] = ",".join([f'"{first[0]}\nx"', *first[1:]])
    samples = tmp_path / "samples.csv"
    samples.write_text("\n".join(rows) + "\n")
    msg = _run(capsys, samples=samples, out=tmp_path / "o")
    assert f"{samples} line 2, column sample_id: " in msg and "line break" in msg, msg
    assert repr(f"{first[0]}\nx") in msg
