"""Issue 10, items 7, 9, 10, 11 (files), 14, 15 (calib): impossible input is refused in
one line naming file, line and column (exit 2); BOMs are read; all JSON is strict; the
names of unidentifiable combinations do not flip between runs."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from calib.errors import ConfigError, DataError
from calib.gauge import load_gauge
from calib.identifiability import analyse, canonical_sign
from calib.problem import Problem
from calib.report import to_json
from calib.robot import DEFAULT_RANGE_MM, load_robot, save_robot
from calib.samples import load_samples
from rig.cli import build_parser, main
from rig.config import load_rig
from sim.profile import load_profile
from tests.conftest import GAUGES, ROBOT, ROOT, scenario

EXAMPLE = ROOT / "examples" / "plate_block_angles" / "samples.csv"
GAUGE = GAUGES / "plate_block_angles.yaml"
COLUMNS = EXAMPLE.read_text().splitlines()[0].split(",")


def _one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _calibrate(capsys: pytest.CaptureFixture[str], tmp_path: Path, *, robot: Path = ROBOT,
               gauge: Path = GAUGE, samples: Path = EXAMPLE) -> str:
    out = tmp_path / "out"
    msg = _one_line_exit_2(capsys, ["calibrate", "--robot", str(robot), "--gauge", str(gauge),
                                    "--samples", str(samples), "--out", str(out)])
    assert not (out / "report.json").exists() and not (out / "robot_calibrated.yaml").exists()
    return msg


def _csv_with(tmp_path: Path, line: int, column: str, value: str) -> Path:
    """The example CSV with one cell (1-based file line, column name) replaced."""
    rows = EXAMPLE.read_text().splitlines()
    cells = rows[line - 1].split(",")
    cells[COLUMNS.index(column)] = value
    rows[line - 1] = ",".join(cells)
    path = tmp_path / "samples.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


# ---------------------------------------------------------------- item 7: range, limits
def test_reading_beyond_the_indicator_range_names_line_and_column(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    msg = _calibrate(capsys, tmp_path, samples=_csv_with(tmp_path, 14, "reading_mm", "500"))
    assert "samples.csv line 14, column reading_mm: 500 mm is outside the indicator's range " \
           "[-0.1, 12.7] mm" in msg, msg


def test_a_file_in_micrometres_is_refused(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    rows = EXAMPLE.read_text().splitlines()
    k = COLUMNS.index("reading_mm")
    um = [rows[0]] + [",".join(c if i != k else f"{float(c) * 1000:.3f}"
                               for i, c in enumerate(r.split(","))) for r in rows[1:]]
    path = tmp_path / "samples.csv"
    path.write_text("\n".join(um) + "\n")
    msg = _calibrate(capsys, tmp_path, samples=path)
    assert "samples.csv line 2, column reading_mm" in msg and "outside the indicator's range" \
        in msg, msg


@pytest.mark.parametrize(("column", "value", "text"), [
    ("q2_deg", "131.2", "131.2 deg is outside the joint limit [-120, 90] deg"),
    ("q3_deg", "1e9", "1e+09 deg is outside the joint limit [-90, 220] deg"),
])
def test_joint_beyond_its_limit_names_line_and_column(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], column: str, value: str,
        text: str) -> None:
    msg = _calibrate(capsys, tmp_path, samples=_csv_with(tmp_path, 14, column, value))
    assert f"samples.csv line 14, column {column}: {text}" in msg, msg


def test_range_mm_defaults_validates_and_round_trips(tmp_path: Path) -> None:
    nominal = load_robot(ROBOT)
    assert nominal.tool.range == pytest.approx((-1e-4, 0.0127))
    text = ROBOT.read_text()
    assert "range_mm" in text
    bare = tmp_path / "bare.yaml"
    bare.write_text(text.replace("  range_mm: [-0.1, 12.7]", "  # no range"))
    assert load_robot(bare).tool.range == pytest.approx(tuple(v / 1e3 for v in
                                                              DEFAULT_RANGE_MM))
    custom = tmp_path / "custom.yaml"
    custom.write_text(text.replace("range_mm: [-0.1, 12.7]", "range_mm: [0, 25.4]"))
    robot = load_robot(custom)
    assert robot.tool.range == pytest.approx((0.0, 0.0254))
    save_robot(robot, tmp_path / "back.yaml")          # what a calibration writes
    assert load_robot(tmp_path / "back.yaml").tool.range == robot.tool.range
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("range_mm: [-0.1, 12.7]", "range_mm: [12.7, 0]"))
    with pytest.raises(ConfigError, match=r"bad\.yaml line \d+: tool\.range_mm: .*min < max"):
        load_robot(bad)


# ------------------------------------------------- item 9: duplicates, booleans as numbers
def test_duplicated_csv_column_is_refused(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    rows = EXAMPLE.read_text().splitlines()
    rows = [r + "," + r.split(",")[3] for r in rows]  # q2_deg once more, at the end
    path = tmp_path / "samples.csv"
    path.write_text("\n".join(rows) + "\n")
    msg = _calibrate(capsys, tmp_path, samples=path)
    assert "samples.csv line 1, column 'q2_deg': given twice (fields 4 and 11)" in msg, msg


def test_duplicate_yaml_key_names_file_and_line(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    text = ROBOT.read_text()
    robot = tmp_path / "robot.yaml"
    robot.write_text(text.replace("  length_mm: 120.0\n", "  length_mm: 120.0\n  length_mm: 150\n"))
    line = robot.read_text().splitlines().index("  length_mm: 150") + 1
    msg = _calibrate(capsys, tmp_path, robot=robot)
    assert f"robot.yaml line {line}: duplicate key 'length_mm' (first given on line " \
           f"{line - 1})" in msg, msg


def _dup_first_key(src: Path, dst: Path) -> int:
    """Copy ``src`` with its first top-level ``key: value`` line repeated; return its line."""
    lines = src.read_text().splitlines()
    k = next(i for i, s in enumerate(lines) if s and s[0].isalpha() and ":" in s)
    dst.write_text("\n".join([*lines[: k + 1], lines[k], *lines[k + 1:]]) + "\n")
    return k + 2


@pytest.mark.parametrize(("src", "loader"), [
    (ROBOT, load_robot), (GAUGE, load_gauge),
    (ROOT / "configs" / "rigs" / "twin.yaml", load_rig),
    (ROOT / "configs" / "twins" / "default.yaml", load_profile),
])
def test_every_yaml_loader_refuses_duplicate_keys(tmp_path: Path, src: Path,
                                                  loader: Callable[[Path], object]) -> None:
    dst = tmp_path / src.name
    line = _dup_first_key(src, dst)
    with pytest.raises(DataError, match=rf"{dst.name} line {line}: duplicate key"):
        loader(dst)


@pytest.mark.parametrize("loader", [load_robot, load_gauge, load_rig, load_profile])
@pytest.mark.parametrize(("text", "line", "char"), [
    ("\x00\x01", 1, "control character 0x00"),
    ("name: a\nlinks:\n  - \x07\n", 3, "control character 0x07"),
    ("name: a\n\ufffe: 1\n", 2, "character U+FFFE"),
], ids=["nul-first", "bell-line-3", "non-character"])
def test_a_control_character_in_yaml_is_one_error_naming_file_and_line(
        tmp_path: Path, loader: Callable[[Path], object], text: str, line: int,
        char: str) -> None:
    """Hostile-test D6: PyYAML refuses a control character while the loader is being
    built, which was outside the error handling: a ReaderError traceback out of every
    YAML loader. Now the DataError every other YAML slip is."""
    path = tmp_path / "bin.yaml"
    path.write_text(text)
    with pytest.raises(DataError) as err:
        loader(path)
    assert str(err.value) == f"{path} line {line}: not valid YAML ({char})"


def test_a_control_character_in_a_robot_yaml_is_one_line_from_export(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """D6 as reported: ``export --robot bin.yaml`` printed a traceback; nothing written."""
    path = tmp_path / "bin.yaml"
    path.write_bytes(b"\x00\x01")
    out = tmp_path / "x.json"
    msg = _one_line_exit_2(capsys, ["export", "--robot", str(path), "--format", "json",
                                    "--out", str(out)])
    assert msg == f"dialcal: error: {path} line 1: not valid YAML (control character 0x00)"
    assert not out.exists()


@pytest.mark.parametrize(("value", "got"), [
    ("yes", "True (YAML reads yes/no/on/off/true/false as booleans)"),
    ("'5'", "the text '5'"),
    (".nan", "nan"),
    (".inf", "inf"),
])
def test_non_numbers_where_numbers_belong_name_file_and_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], value: str, got: str) -> None:
    robot = tmp_path / "robot.yaml"
    robot.write_text(ROBOT.read_text().replace(
        "{alpha_deg: -90, a_mm: 0, d_mm: 1030.37534", f"{{alpha_deg: -90, a_mm: 0, d_mm: {value}"))
    line = next(i + 1 for i, s in enumerate(robot.read_text().splitlines())
                if f"d_mm: {value}" in s)
    msg = _calibrate(capsys, tmp_path, robot=robot)
    assert f"robot.yaml line {line}: joints[3].d_mm: expected a finite number, got {got}" \
        in msg, msg


def test_gauge_booleans_are_not_lengths(tmp_path: Path) -> None:
    gauge = tmp_path / "gauge.yaml"
    gauge.write_text(GAUGE.read_text().replace("separation_mm: 100", "separation_mm: yes"))
    with pytest.raises(ConfigError, match=r"gauge\.yaml line \d+: constraints\[0\]"
                                          r"\.separation_mm: expected a finite number"):
        load_gauge(gauge)


def test_yaml_1_2_exponents_are_numbers(tmp_path: Path) -> None:
    robot = tmp_path / "robot.yaml"
    robot.write_text(ROBOT.read_text().replace("length_mm: 120.0", "length_mm: 1.2e2"))
    assert load_robot(robot).tool.length == pytest.approx(0.12)


# ---------------------------- W3a/W3b: physical bounds, YAML 1.1 number forms refused
def _robot_with(tmp_path: Path, old: str, new: str) -> tuple[Path, int]:
    """The robot YAML with ``old`` replaced by ``new`` (once); the file and its line."""
    text = ROBOT.read_text()
    assert text.count(old) == 1, old
    path = tmp_path / "robot.yaml"
    path.write_text(text.replace(old, new))
    last = new.splitlines()[-1]
    line = next(i + 1 for i, s in enumerate(path.read_text().splitlines()) if last in s)
    return path, line


D4 = "d_mm: 1030.37534"


@pytest.mark.parametrize(("old", "new", "key", "text"), [
    # W3a: 1e300 overflowed the kinematics and `dialcal check` exited 0 ("rank 0")
    (D4, "d_mm: 1e300", "joints[3].d_mm", "expected |value| <= 10000 mm"),
    ("a_mm: 900.32123", "a_mm: -20000", "joints[1].a_mm", "expected |value| <= 10000 mm"),
    ("alpha_deg: 90, a_mm: -206", "alpha_deg: 400, a_mm: -206", "joints[2].alpha_deg",
     "expected |value| <= 360 deg"),
    ("theta_deg: 90}", "theta_deg: -1e300}", "joints[4].theta_deg",
     "expected |value| <= 360 deg"),
    ("d_mm: 0, theta_deg: -90}", "d_mm: 0, theta_deg: -90, beta_deg: 361}",
     "joints[1].beta_deg", "expected |value| <= 360 deg"),
    ("length_mm: 120.0", "length_mm: 2500", "tool.length_mm", "expected a value in (0, 2000] mm"),
    ("length_mm: 120.0", "length_mm: 0", "tool.length_mm", "expected a value in (0, 2000] mm"),
    ("offset_x_mm: 0.0", "offset_x_mm: 1500", "tool.offset_x_mm",
     "expected |value| <= 1000 mm"),
    ("offset_y_mm: 0.0", "offset_y_mm: -1e300", "tool.offset_y_mm",
     "expected |value| <= 1000 mm"),
    ("ball_radius_mm: 1.0", "ball_radius_mm: 0", "tool.ball_radius_mm",
     "expected a value in (0, 50] mm"),
    ("ball_radius_mm: 1.0", "ball_radius_mm: 60", "tool.ball_radius_mm",
     "expected a value in (0, 50] mm"),
    ("ball_radius_mm: 1.0", "ball_radius_mm: 1.0\n  gain_error_ppm: 2e5",
     "tool.gain_error_ppm", "expected |value| <= 100000 ppm"),
    ("range_mm: [-0.1, 12.7]", "range_mm: [-0.1, 12700]", "tool.range_mm[1]",
     "expected |value| <= 1000 mm"),
    ("  - [-360, 360]", "  - [-360, 800]", "joint_limits_deg[5][1]",
     "expected |value| <= 720 deg"),
])
def test_robot_numbers_beyond_their_physical_bound_are_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str, new: str, key: str,
        text: str) -> None:
    robot, line = _robot_with(tmp_path, old, new)
    msg = _one_line_exit_2(capsys, ["check", "--robot", str(robot), "--gauge", str(GAUGE),
                                    "--samples", str(EXAMPLE)])
    assert f"robot.yaml line {line}: {key}: {text}" in msg, msg


@pytest.mark.parametrize(("value", "why"), [
    ("1:30", "base 60 (1:30 = 90)"),          # W3b: was read as 90 mm
    ("1:30.5", "base 60"),
    ("-1:00:00", "base 60"),
    ("0x10", "hexadecimal, octal and binary"),  # was 16 mm
    ("0o17", "hexadecimal, octal and binary"),
    ("0b101", "hexadecimal, octal and binary"),
    ("017", "leading 0 as octal (017 = 15)"),  # was 15 mm
    ("1_000", "digit separators '_'"),         # was 1000 mm
    ("1_000.5", "digit separators '_'"),
])
def test_yaml_1_1_number_forms_are_not_numbers(tmp_path: Path, value: str, why: str) -> None:
    robot, line = _robot_with(tmp_path, D4, f"d_mm: {value}")
    with pytest.raises(ConfigError) as exc:
        load_robot(robot)
    msg = str(exc.value)
    assert f"robot.yaml line {line}: joints[3].d_mm: expected a finite number, got the " \
           f"text {value!r}: " in msg and why in msg, msg
    assert len(msg.splitlines()) == 1


@pytest.mark.parametrize(("value", "mm"), [
    ("1030", 1030.0), ("+1030.5", 1030.5), ("1.0305e3", 1030.5), ("1.0305E+3", 1030.5),
    ("103050e-2", 1030.5), ("0", 0.0), ("-0.5", -0.5), (".5", 0.5), ("007.5", 7.5),
])
def test_plain_decimal_numbers_are_read(tmp_path: Path, value: str, mm: float) -> None:
    robot, _ = _robot_with(tmp_path, D4, f"d_mm: {value}")
    assert load_robot(robot).dh[3, 1] == pytest.approx(mm / 1000.0)


def test_written_angles_beyond_one_turn_load_back(tmp_path: Path) -> None:
    """A fit may move a theta of 359.5 deg past 360: the file wraps it by a whole turn
    (the same kinematics), so it loads back within the +-360 deg bound."""
    robot = load_robot(ROBOT)
    kin = robot.kin_vector()
    kin[4 * 5] = np.radians(361.25)       # joint 5 theta
    moved = robot.with_kin_vector(kin)
    save_robot(moved, tmp_path / "back.yaml")
    back = load_robot(tmp_path / "back.yaml")
    assert np.degrees(back.dh[4, 0]) == pytest.approx(1.25)
    np.testing.assert_allclose(np.cos(back.dh[:, 0]), np.cos(moved.dh[:, 0]), atol=1e-12)
    np.testing.assert_allclose(np.sin(back.dh[:, 0]), np.sin(moved.dh[:, 0]), atol=1e-12)


@pytest.mark.parametrize(("old", "new", "key", "text"), [
    ("point_mm: [1400, 0, 400]", "point_mm: [1400, 0, 1e300]", "faces[0].point_mm[2]",
     "expected |value| <= 100000 mm"),
    ("point_mm: [1400, 0, 400]", "point_mm: [1.4e8, 0, 400]", "faces[0].point_mm[0]",
     "expected |value| <= 100000 mm"),
    ("size_mm: [600, 400]", "size_mm: [600, 0]", "faces[0].size_mm[1]",
     "expected a value in (0, 100000] mm"),
    ("size_mm: [600, 400]", "size_mm: [-600, 400]", "faces[0].size_mm[0]",
     "expected a value in (0, 100000] mm"),
    ("size_mm: [600, 400]", "size_mm: [1e300, 400]", "faces[0].size_mm[0]",
     "expected a value in (0, 100000] mm"),
    ("size_mm: [600, 400]", "size_mm: [.inf, 400]", "faces[0].size_mm[0]",
     "expected a finite number"),
    ("separation_mm: 100", "separation_mm: 1e300", "constraints[0].separation_mm",
     "expected |value| <= 100000 mm"),
    ("size_mm: [600, 400]", "size_mm: [6_00, 400]", "faces[0].size_mm[0]",
     "expected a finite number, got the text '6_00': digit separators"),
])
def test_gauge_numbers_beyond_their_physical_bound_are_refused(
        tmp_path: Path, old: str, new: str, key: str, text: str) -> None:
    src = GAUGE.read_text()
    assert src.count(old) == 1, old
    gauge = tmp_path / "gauge.yaml"
    gauge.write_text(src.replace(old, new))
    line = next(i + 1 for i, s in enumerate(gauge.read_text().splitlines()) if new in s)
    with pytest.raises(ConfigError) as exc:
        load_gauge(gauge)
    # an entry that names itself is named beside the line (faces[0] is the plate; a
    # constraint has no name)
    entry = " (id plate)" if key.startswith("faces[0]") else ""
    assert f"gauge.yaml line {line}{entry}: {key}: {text}" in str(exc.value), exc.value


@pytest.mark.parametrize(("u_axis", "text"), [
    ("[0, 0, 0]", "u_axis must be a non-zero vector, got [0.0, 0.0, 0.0]"),
    ("[0, 0, 2]", "u_axis [0.0, 0.0, 2.0] is parallel to the normal"),
])
def test_gauge_u_axis_zero_is_called_zero(tmp_path: Path, u_axis: str, text: str) -> None:
    src = GAUGE.read_text()
    first = src.index("u_axis: [1, 0, 0]")
    gauge = tmp_path / "gauge.yaml"
    gauge.write_text(src[:first] + f"u_axis: {u_axis}" + src[first + len("u_axis: [1, 0, 0]"):])
    with pytest.raises(ConfigError, match=r"gauge\.yaml line \d+: faces\[0\] \(plate\): ") \
            as exc:
        load_gauge(gauge)
    assert text in str(exc.value), exc.value


# ------------------------------------- W3c: CSV numbers are plain decimal, ASCII digits
@pytest.mark.parametrize(("column", "value"), [
    ("reading_mm", "0_3"),        # float() read it as 3.0
    ("q1_deg", "1_000"),
    ("reading_mm", "0x1"),
    ("reading_mm", "\u0663"),     # ARABIC-INDIC DIGIT THREE: float() read it as 3.0
    ("reading_mm", "\uff13.5"),   # FULLWIDTH DIGIT THREE
    ("reading_mm", "3,5"),        # a decimal comma: one field more, refused by count
    ("q2_deg", "1.2.3"),
    ("q2_deg", "1e"),
    ("q2_deg", ""),
])
def test_csv_numbers_must_be_plain_decimal(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           column: str, value: str) -> None:
    msg = _calibrate(capsys, tmp_path, samples=_csv_with(tmp_path, 14, column, value))
    if "," in value:
        assert "samples.csv line 14: expected" in msg, msg
        return
    assert f"samples.csv line 14, column {column}: " in msg, msg
    assert ("expected a plain decimal number" in msg and f"got {value!r}" in msg) or \
        (value == "" and "empty, expected a number" in msg), msg


@pytest.mark.parametrize(("value", "mm"), [
    ("3.25", 3.25), (" 3.25 ", 3.25), ("+3.25", 3.25), ("3.", 3.0), (".5", 0.5),
    ("3.25e0", 3.25), ("325E-2", 3.25), ("3", 3.0),
])
def test_csv_plain_decimal_forms_are_read(tmp_path: Path, value: str, mm: float) -> None:
    samples = load_samples(_csv_with(tmp_path, 14, "reading_mm", value))
    assert samples.reading[12] == pytest.approx(mm / 1000.0)


@pytest.mark.parametrize(("cell", "shown"), [
    ("pl\x00ate", r"'pl\x00ate'"),
    ("\ufeffplate", r"'\ufeffplate'"),
    ("plate\u200b", r"'plate\u200b'"),
])
def test_invisible_characters_in_a_face_cell_are_shown_escaped(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], cell: str, shown: str) -> None:
    line = next(i + 1 for i, r in enumerate(EXAMPLE.read_text().splitlines())
                if ",plate," in r)
    msg = _calibrate(capsys, tmp_path, samples=_csv_with(tmp_path, line, "face", cell))
    assert f"samples.csv line {line}, column face" in msg, msg
    assert f"unknown face {shown} (it holds invisible characters; did you mean 'plate'?" \
        in msg, msg
    assert cell not in msg and msg.isprintable(), repr(msg)


# ------------------------------------------------------------- item 10: BOM, not UTF-8
def test_utf8_bom_is_accepted_in_csv_and_yaml(tmp_path: Path) -> None:
    csv_bom = tmp_path / "samples.csv"
    csv_bom.write_bytes(b"\xef\xbb\xbf" + EXAMPLE.read_bytes())
    robot_bom = tmp_path / "robot.yaml"
    robot_bom.write_bytes(b"\xef\xbb\xbf" + ROBOT.read_bytes())
    plain, bom = load_samples(EXAMPLE), load_samples(csv_bom, robot=load_robot(robot_bom))
    np.testing.assert_array_equal(bom.q, plain.q)
    assert list(bom.sample_id) == list(plain.sample_id)
    a, b = load_robot(robot_bom), load_robot(ROBOT)
    np.testing.assert_array_equal(a.dh, b.dh)
    assert a.name == b.name and a.tool == b.tool


def test_non_utf8_samples_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = EXAMPLE.read_bytes().split(b"\n")
    rows[4] = rows[4].replace(b"s0003", b"s\xe90003")  # latin-1 e-acute
    path = tmp_path / "samples.csv"
    path.write_bytes(b"\n".join(rows))
    msg = _calibrate(capsys, tmp_path, samples=path)
    assert "samples.csv line 5: not UTF-8 text" in msg and "0xe9" in msg, msg


# --------------------------------------------------------- item 11: files and options
def test_samples_path_that_is_a_directory(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    msg = _calibrate(capsys, tmp_path, samples=tmp_path)
    assert "is a directory, expected a samples file" in msg, msg


def _out_argv(command: str, out: Path) -> list[str]:
    io = ["--robot", str(ROBOT), "--gauge", str(GAUGE)]
    if command == "synth":
        return [command, *io, "--out", str(out), "--n-train", "40", "--n-test", "0"]
    extra = ["--methods", "lm", "--method", "lm"] if command == "compare" else []
    return [command, *io, "--samples", str(EXAMPLE), "--out", str(out), *extra]


@pytest.mark.parametrize("command", ["calibrate", "compare", "synth"])
@pytest.mark.parametrize("where", ["existing file", "under a file"])
def test_out_that_cannot_be_a_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     command: str, where: str) -> None:
    blocker = tmp_path / "taken"
    blocker.write_text("keep me\n")
    out = blocker if where == "existing file" else blocker / "sub" / "out"
    with pytest.raises(SystemExit) as exc:
        main(_out_argv(command, out))
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert len(err.strip().splitlines()) == 1 and "--out" in err and str(blocker) in err, err
    assert blocker.read_text() == "keep me\n"


def test_out_without_write_access(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """The tests run as root, which may write anywhere: the refusal of the OS is simulated
    (os.access is what the check asks)."""
    import rig.cli

    monkeypatch.setattr(rig.cli.os, "access", lambda path, mode: False)
    with pytest.raises(SystemExit) as exc:
        main(_out_argv("calibrate", tmp_path / "new"))
    err = capsys.readouterr().err
    assert exc.value.code == 2 and f"no write access to {tmp_path}" in err, err
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("argv", [
    ["check", "--rtol", "nan"], ["check", "--rtol", "0"], ["check", "--rtol", "2"],
    ["check", "--noise-mm", "inf"], ["check", "--noise-mm", "-1"],
    ["check", "--prior-length-mm", "nan"],
    ["calibrate", "--out", "o", "--reject-sigma", "-1"],
    ["calibrate", "--out", "o", "--reject-sigma", "nan"],
    ["calibrate", "--out", "o", "--noise-mm", "nan"],
    ["calibrate", "--out", "o", "--seed", "-3"],
    ["compare", "--out", "o", "--noise-mm", "0"],
    ["synth", "--out", "o", "--patch-mm", "0", "50"],
    ["synth", "--out", "o", "--n-train", "0"],
    ["synth", "--out", "o", "--n-test", "-1"],
    ["synth", "--out", "o", "--tilt-deg", "95"],
    ["synth", "--out", "o", "--noise-mm", "-0.001"],
    ["synth", "--out", "o", "--repeatability-deg", "inf"],
])
def test_option_values_are_validated(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     argv: list[str]) -> None:
    files = ["--robot", str(ROBOT), "--gauge", str(GAUGE)]
    if argv[0] != "synth":
        files += ["--samples", str(EXAMPLE)]
    argv = [str(tmp_path / a) if a == "o" else a for a in argv]
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([argv[0], *files, *argv[1:]])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1, err
    option = next(a for a in reversed(argv) if a.startswith("--") and a != "--out")
    assert f"argument {option}: expected" in err, err


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from calib import __version__

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"dialcal {__version__}"


# --------------------------------------------------------------- item 14: strict JSON
def _strict(text: str) -> object:
    def refuse(name: str) -> None:
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_to_json_writes_null_for_non_finite_numbers() -> None:
    data = {"a": [1.0, float("nan"), np.float64("inf")], "b": np.array([[1, 2], [3, 4]]),
            "c": -math.inf, "d": np.int64(3), "e": (np.nan,)}
    assert _strict(to_json(data)) == {"a": [1.0, None, None], "b": [[1, 2], [3, 4]],
                                      "c": None, "d": 3, "e": [None]}


def test_report_and_comparison_json_are_strict(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """PSO pads its residual-RMS history with NaN: report.json used to hold bare NaN."""
    out = tmp_path / "out"
    main(["compare", "--robot", str(ROBOT), "--gauge", str(GAUGE), "--samples", str(EXAMPLE),
          "--out", str(out), "--methods", "pso,lm", "--method", "lm"])
    capsys.readouterr()
    report = _strict((out / "report.json").read_text())
    assert isinstance(report, dict)
    assert None in report["methods"]["pso"]["rms_history_mm"]
    _strict((out / "comparison.json").read_text())


# ---------------------------------------------- item 15: face id case, canonical names
def test_wrong_case_face_id_names_file_line_and_the_right_id(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line = next(i + 1 for i, r in enumerate(EXAMPLE.read_text().splitlines())
                if ",plate," in r)
    msg = _calibrate(capsys, tmp_path, samples=_csv_with(tmp_path, line, "face", "Plate"))
    assert f"samples.csv line {line}, column face" in msg and "unknown face 'Plate'" in msg \
        and "did you mean 'plate'?" in msg, msg


def test_unidentifiable_combinations_are_named_the_same_in_every_run() -> None:
    """Other seeds and another order of the same touches used to flip 'a6 - tool_x' into
    'tool_x - a6' (and reorder the list)."""
    names = set()
    for seed in (0, 1, 2):
        sc = scenario("plate_block_angles", seed, n_train=60, n_test=0)
        for perm in (np.arange(60), np.random.default_rng(seed).permutation(60)):
            ident = analyse(Problem(sc.nominal, sc.gauge, sc.samples.subset(perm)))
            names.add(ident.combinations)
    assert len(names) == 1, names
    assert "a6 - tool_x" in next(iter(names))


def test_canonical_sign_makes_the_largest_component_positive() -> None:
    basis = np.array([[0.6, -0.1], [-0.8, 0.7], [0.0, -0.7]])
    out = canonical_sign(basis)
    np.testing.assert_allclose(out, [[-0.6, -0.1], [0.8, 0.7], [0.0, -0.7]])  # tie: first wins
    # a tie (to rounding) goes to the first parameter, whichever side the noise is on
    a = canonical_sign(np.array([[-1.0], [1.0 + 1e-13]]))
    b = canonical_sign(np.array([[-1.0 - 1e-13], [1.0]]))
    assert a[0, 0] > 0 and b[0, 0] > 0


def test_a_column_without_a_name_is_named_by_its_place(tmp_path: Path) -> None:
    """A header with an empty field (a spreadsheet's trailing comma) is refused as a
    column without a name, at its place; not as a key with no unit that should be
    'sample_id' (millimetres)."""
    from calib.samples import load_table

    path = tmp_path / "j.csv"
    path.write_text("sample_id,q1_deg,,q2_deg\na,1,,2\n")
    with pytest.raises(DataError) as err:
        load_table(path, ("q1_deg", "q2_deg"))
    assert str(err.value) == (f"{path} line 1, field 3: no column name (a stray or "
                              "trailing comma?); expected sample_id,q1_deg,q2_deg")


def test_a_sample_id_with_a_line_break_is_refused(tmp_path: Path) -> None:
    """A quoted sample_id holding a line break (a spreadsheet cell with Alt+Enter) was
    taken: every message naming the row by it (compensate's 'X.csv line 3 (sample
    far<newline>front): not in configuration ...') then broke over two lines, its line
    number the record's last. Refused in one line, at the line the record starts, with
    the id as written (repr)."""
    from calib.samples import load_table

    path = tmp_path / "x.csv"
    path.write_text('sample_id,q1_deg\n"far\nfront",1\n')
    with pytest.raises(DataError) as err:
        load_table(path, ("q1_deg",))
    text = str(err.value)
    assert "\n" not in text and "'far\\nfront'" in text, text
    assert text.startswith(f"{path} line 2, column sample_id: "), text
    path.write_text("sample_id,q1_deg\nfar\u00a0front\u00e9,1\n", encoding="utf-8")
    assert list(load_table(path, ("q1_deg",)).sample_id) == ["far\u00a0front\u00e9"]
