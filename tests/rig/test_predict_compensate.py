"""Issue 13 items 1-2: ``dialcal predict`` and ``dialcal compensate`` run through
``rig.cli.main`` on a calibrated YAML made here (a perturbed JR680, compliant)."""

from __future__ import annotations

import csv
import importlib.util
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.compliance import robot_link_angles
from calib.configuration import configuration, describe
from calib.gauge import load_gauge
from calib.kinematics import KIN_NAMES, flange, geometric_jacobian, stylus
from calib.model import compensate_joints, predict, tool_frames
from calib.robot import Robot, load_robot, save_robot
from calib.synthetic import perturb_robot
from rig.cli import main
from rig.compensate import FRAME_NOTE
from rig.program import load_program
from tests.conftest import GAUGES, ROBOT

ROOT = Path(__file__).resolve().parents[2]
PROGRAM = ROOT / "configs" / "programs" / "jr680_plate_block_angles_80.yaml"
GAUGE = GAUGES / "plate_block_angles.yaml"
Q = [f"q{i}_deg" for i in range(1, 7)]
C_COMPLIANT = np.array([0.05, 0.05, 0.1, 0.5, 0.5, 1.0]) * 1e-6


def _robots(tmp: Path, compliant: bool = True) -> tuple[Path, Path, Robot, Robot]:
    """NOM.yaml and CAL.yaml (a perturbed copy, 2-4 mm off, with a calibration: block),
    both compliant (sag 0.1-0.5 mm) or both rigid; and the two models as loaded."""
    nominal = load_robot(ROBOT)
    assert nominal.compliance is not None
    nominal = (replace(nominal, compliance=replace(nominal.compliance, c=C_COMPLIANT))
               if compliant else replace(nominal, mass=None, compliance=None))
    cal = perturb_robot(nominal, np.random.default_rng(3))
    nom_path, cal_path = tmp / "nominal.yaml", tmp / "cal.yaml"
    save_robot(nominal, nom_path)
    save_robot(cal, cal_path, calibration={"method": "lm", "converged": True})
    return nom_path, cal_path, load_robot(nom_path), load_robot(cal_path)


@pytest.fixture(scope="module")
def robots(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Robot, Robot]:
    return _robots(tmp_path_factory.mktemp("robots"))


def _poses(robot: Robot, n: int, seed: int, share: float = 0.6) -> np.ndarray:
    """Joint angles (n, 6) rad within ``share`` of the joint limits, off the
    singularities (the wrist's: |sin(theta5 + q5)| > 0.2, joint 5's D-H offset
    included; the flange Jacobian's smallest singular value above
    0.05: near the elbow's, at q3 ~ 100 deg, a 3 mm correction needs more than the
    solve's iterations and is flagged unreachable, which a later test checks)."""
    lim = robot.joint_limits
    q = np.random.default_rng(seed).uniform(share * lim[:, 0], share * lim[:, 1], (8 * n, 6))
    _, jac = geometric_jacobian(robot.kin_vector(), q)
    ok = ((np.abs(np.sin(q[:, 4] + robot.dh[4, 0])) > 0.2)
          & (np.linalg.svd(jac, compute_uv=False)[:, -1] > 0.05))
    assert ok.sum() >= n
    return q[ok][:n]


def _write(path: Path, header: list[str], rows: list[list[object]]) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def _joints_csv(path: Path, q: np.ndarray, reading_mm: np.ndarray | None = None) -> Path:
    header = ["sample_id", *Q] + ([] if reading_mm is None else ["reading_mm"])
    rows: list[list[object]] = [[f"j{k:03d}", *(repr(float(v)) for v in np.degrees(q[k])),
             *([] if reading_mm is None else [repr(float(reading_mm[k]))])]
            for k in range(q.shape[0])]
    return _write(path, header, rows)


def _read(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return list(rows[0].keys()), rows


def _col(rows: list[dict[str, str]], names: list[str]) -> np.ndarray:
    return np.array([[float(r[c]) for c in names] for r in rows])


def _quat_by_hand(r: np.ndarray) -> np.ndarray:
    """w, x, y, z of a rotation matrix (Shepperd's trace form, w >= 0 for these poses)."""
    w = 0.5 * math.sqrt(max(0.0, 1.0 + np.trace(r)))
    if w > 0.1:
        return np.array([w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w),
                         (r[1, 0] - r[0, 1]) / (4 * w)])
    raise AssertionError("pick poses with w > 0.1 for the hand check")


def _frame(quat: np.ndarray, pos_m: np.ndarray) -> np.ndarray:
    """A 4x4 frame from a unit quaternion w, x, y, z (written out by hand) and a position."""
    w, x, y, z = quat
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = r, pos_m
    return t


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angles (N,) rad between rotation matrices (N, 3, 3), by the rotation
    vector of a^T b (scipy), not the model's own residual."""
    from scipy.spatial.transform import Rotation

    return np.linalg.norm(Rotation.from_matrix(np.swapaxes(a, 1, 2) @ b).as_rotvec(), axis=1)


# ---------------------------------------------------------------- predict


def test_predict_writes_the_full_model_and_matches_the_kinematics_by_hand(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path) -> None:
    """P.csv repeats J.csv and holds calib.model.predict (sag included); a few rows
    checked by hand: the D-H stylus at the sagged link angles, and the quaternion of the
    flange rotation written out."""
    _, cal_path, _, cal = robots
    q = _poses(cal, 30, 1)
    r_mm = np.linspace(0.0, 8.0, 30)
    j = _joints_csv(tmp_path / "j.csv", q, r_mm)
    out = tmp_path / "p.csv"
    assert main(["predict", "--robot", str(cal_path), "--joints", str(j), "--out", str(out)]) == 0
    header, rows = _read(out)
    assert header == ["sample_id", *Q, "reading_mm", "x_mm", "y_mm", "z_mm", "flange_x_mm",
                      "flange_y_mm", "flange_z_mm", "qw", "qx", "qy", "qz"]
    assert [r["sample_id"] for r in rows] == [f"j{k:03d}" for k in range(30)]
    assert np.allclose(np.radians(_col(rows, Q)), q, atol=1e-10)
    assert np.allclose(_col(rows, ["reading_mm"])[:, 0], r_mm, atol=1e-9)
    p = predict(cal, q, r_mm / 1e3)
    ball = _col(rows, ["x_mm", "y_mm", "z_mm"]) / 1e3
    assert np.allclose(ball, p.ball, atol=1e-11)
    assert np.allclose(_col(rows, ["flange_x_mm", "flange_y_mm", "flange_z_mm"]) / 1e3,
                       p.flange[:, :3, 3], atol=1e-11)
    # independent: the kinematics at the sagged link angles, quaternions by hand
    link = robot_link_angles(cal, q)
    kin = cal.kin_vector()
    by_hand = stylus(kin, link, r_mm / 1e3)
    assert np.max(np.linalg.norm(ball - by_hand, axis=1)) < 1e-11
    sag = np.linalg.norm(stylus(kin, q, r_mm / 1e3) - by_hand, axis=1)
    assert np.max(sag) > 1e-4                   # compliance really is in the prediction
    quat = _col(rows, ["qw", "qx", "qy", "qz"])
    assert np.allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-11)
    t = flange(kin, link)
    checked = 0
    for k in range(30):
        if 1.0 + np.trace(t[k, :3, :3]) > 0.04:
            assert np.allclose(quat[k], _quat_by_hand(t[k, :3, :3]), atol=1e-11)
            assert np.allclose(_frame(quat[k], t[k, :3, 3])[:3, :3], t[k, :3, :3], atol=1e-10)
            checked += 1
    assert checked >= 10
    assert np.all(quat[:, 0] >= 0)


def test_predict_without_readings_is_at_reading_zero(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path) -> None:
    nom_path, _, nominal, _ = robots
    q = _poses(nominal, 5, 2)
    out = tmp_path / "p.csv"
    assert main(["predict", "--robot", str(nom_path), "--joints",
                 str(_joints_csv(tmp_path / "j.csv", q)), "--out", str(out)]) == 0
    _, rows = _read(out)
    assert np.all(_col(rows, ["reading_mm"]) == 0.0)
    assert np.allclose(_col(rows, ["x_mm", "y_mm", "z_mm"]) / 1e3, predict(nominal, q).ball,
                       atol=1e-11)


# ---------------------------------------------------------------- compensate


def test_compensated_joints_put_the_calibrated_tool_at_the_nominal_frame(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Joint targets made on the nominal model, corrected: the calibrated tool frame
    (sag included) lands on the nominal one to 1 um and 1 urad, from 1-5 mm off; the
    frame statement is printed."""
    nom_path, cal_path, nominal, cal = robots
    q = _poses(nominal, 60, 3)
    j = _joints_csv(tmp_path / "j.csv", q, np.full(60, 4.0))
    out = tmp_path / "c.csv"
    rc = main(["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
               "--joints", str(j), "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert FRAME_NOTE in captured.out
    assert "does not pin the base frame" in FRAME_NOTE
    header, rows = _read(out)
    assert header == ["sample_id", *Q, "reading_mm", "residual_mm", "residual_deg", "status"]
    assert {r["status"] for r in rows} == {"ok"}
    assert np.all(_col(rows, ["reading_mm"]) == 4.0)       # passed through as given
    qc = np.radians(_col(rows, Q))
    want, got = tool_frames(nominal, q), tool_frames(cal, qc)
    err = np.linalg.norm(got[:, :3, 3] - want[:, :3, 3], axis=1)
    assert np.max(err) < 1e-6
    assert np.max(_angle(got[:, :3, :3], want[:, :3, :3])) < 1e-6
    before = np.linalg.norm(tool_frames(cal, q)[:, :3, 3] - want[:, :3, 3], axis=1)
    assert np.median(before) > 1e-3
    assert np.allclose(_col(rows, ["residual_mm"])[:, 0] / 1e3, err, atol=1e-9)


def test_a_tool_centre_point_is_used_on_both_models(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path) -> None:
    nom_path, cal_path, nominal, cal = robots
    q = _poses(nominal, 10, 4)
    out = tmp_path / "c.csv"
    assert main(["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
                 "--joints", str(_joints_csv(tmp_path / "j.csv", q)), "--out", str(out),
                 "--tcp-mm", "10", "-20", "150"]) == 0
    qc = np.radians(_col(_read(out)[1], Q))
    tcp = np.array([0.01, -0.02, 0.15])
    assert np.allclose(tool_frames(cal, qc, tcp)[:, :3, 3], tool_frames(nominal, q, tcp)[:, :3, 3],
                       atol=1e-6)
    # not the stylus ball: that point is off by the calibration's tool change
    assert not np.allclose(tool_frames(cal, qc)[:, :3, 3], tool_frames(nominal, q)[:, :3, 3],
                           atol=1e-4)


def _poses_csv(path: Path, frames: np.ndarray) -> Path:
    rows: list[list[object]] = []
    for k, t in enumerate(frames):
        quat = _quat_by_hand(t[:3, :3])
        rows.append([f"x{k:03d}", *(repr(float(v)) for v in t[:3, 3] * 1e3),
                     *(repr(float(v)) for v in quat)])
    return _write(path, ["sample_id", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz"],
                  rows)


def _nice_frames(robot: Robot, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Nominal tool frames (n, 4, 4) whose quaternion has w > 0.2 (the hand formula)."""
    q = _poses(robot, 6 * n, seed)
    t = tool_frames(robot, q)
    keep = np.flatnonzero(1.0 + np.trace(t[:, :3, :3], axis1=1, axis2=2) > 0.16)[:n]
    assert keep.size == n
    return q[keep], t[keep]


#: program poses the touch planner's IK seeding (q1 at the target's azimuth, and q5 kept
#: off 0, which it took for the wrist singularity) missed: q5 = 0, and arms reaching
#: over their back
#: (elbow past the vertical, the tool behind the base's azimuth)
HARD_POSES_DEG = np.array([[30.0, 10.0, 40.0, 0.0, 0.0, 20.0],
                           [-60.0, -20.0, 60.0, 30.0, 0.0, -40.0],
                           [10.0, 5.0, 30.0, -90.0, 0.0, 90.0],
                           [-88.3, -25.8, 122.1, 0.5, 8.6, 45.8],
                           [93.3, 10.3, 99.9, 7.3, -68.8, 15.6],
                           [11.3, -0.1, 129.1, 65.7, -72.2, -141.8]])


def test_cartesian_poses_become_joint_targets_on_the_calibrated_model(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path) -> None:
    """X.csv of tool frames (quaternion w, x, y, z written by hand): the joint targets
    put the calibrated tool there to 1 um / 1 urad within the joint limits, solved from
    scratch (no seed given), straight-wrist and over-the-back poses included."""
    nom_path, cal_path, nominal, cal = robots
    _, frames = _nice_frames(nominal, 25, 5)
    hard = tool_frames(nominal, np.radians(HARD_POSES_DEG))
    hard = hard[1.0 + np.trace(hard[:, :3, :3], axis1=1, axis2=2) > 0.16]
    assert len(hard) >= 4
    frames = np.concatenate([frames, hard])
    x = _poses_csv(tmp_path / "x.csv", frames)
    out = tmp_path / "q.csv"
    assert main(["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
                 "--poses", str(x), "--out", str(out)]) == 0
    header, rows = _read(out)
    assert header == ["sample_id", *Q, "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz",
                      "configuration", "residual_mm", "residual_deg", "status"]
    assert {r["status"] for r in rows} == {"ok"}
    assert [r["configuration"] for r in rows] == describe(
        configuration(cal, np.radians(_col(rows, Q))))
    got = tool_frames(cal, np.radians(_col(rows, Q)))
    assert np.max(np.linalg.norm(got[:, :3, 3] - frames[:, :3, 3], axis=1)) < 1e-6
    assert np.max(_angle(got[:, :3, :3], frames[:, :3, :3])) < 1e-6
    assert cal.within_limits(np.radians(_col(rows, Q))).all()


def test_unreachable_and_out_of_limit_rows_are_named_and_exit_3(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """A pose 5 m away is unreachable; a nominal target whose correction pushes a joint
    past its limit is outside the limits. Both named on stderr (sample, residual, the
    joint and its limit), the output still written with the status column, exit 3."""
    nom_path, cal_path, nominal, cal = robots
    # a target at a joint limit, moved inside by half the correction of that joint
    q = _poses(nominal, 1, 6)
    dq = compensate_joints(cal, nominal, q).q[0] - q[0]
    jnt = int(np.argmax(np.abs(dq[:5])))
    lim = nominal.joint_limits[jnt]
    q_edge = q.copy()
    q_edge[0, jnt] = (lim[1] if dq[jnt] > 0 else lim[0]) - 0.5 * dq[jnt]
    q_all = np.vstack([_poses(nominal, 3, 7), q_edge])
    out = tmp_path / "c.csv"
    rc = main(["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
               "--joints", str(_joints_csv(tmp_path / "j.csv", q_all)), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 3, err
    status = [r["status"] for r in _read(out)[1]]
    assert status == ["ok", "ok", "ok", "outside joint limits"]
    line = next(ln for ln in err.splitlines() if "j003" in ln)
    lo, hi = np.degrees(lim)
    assert "line 5" in line and "outside joint limits" in line
    assert f"q{jnt + 1} " in line and f"[{lo:g}, {hi:g}] deg" in line and "residual" in line
    assert "1 of 4 rows not ok" in err and "exit status 3" in err

    _, frames = _nice_frames(nominal, 2, 8)
    far = frames[0].copy()
    far[:3, 3] = [5.0, 0.0, 1.0]
    x = _poses_csv(tmp_path / "x.csv", np.array([frames[1], far]))
    out = tmp_path / "q.csv"
    rc = main(["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
               "--poses", str(x), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 3
    assert [r["status"] for r in _read(out)[1]] == ["ok", "unreachable"]
    line = next(ln for ln in err.splitlines() if "x001" in ln)
    assert "unreachable" in line and "residual" in line and "line 3" in line
    residual_mm = float(line.split("residual ")[1].split(" mm")[0])
    assert residual_mm > 1000.0                 # 5 m out, the JR680 reaches ~2.5 m


def test_a_compensated_program_loads_back_with_every_pose_corrected(tmp_path: Path) -> None:
    """The first 12 touches of the shipped program and two touch targets (at_mm),
    corrected on a rigid pair: the rig's loader reads the output on the calibrated
    model, and every pose it derives (touch, stand-off, end, lift, preload) is the
    corrected nominal one: the calibrated tool at the nominal tool frame. A touch
    target becomes its corrected joint configuration. Via poses (home) are unchanged. A
    further stop of a contact (``same_contact``) stays one."""
    nom_path, cal_path, nominal, cal = _robots(tmp_path, compliant=False)
    gauge = load_gauge(GAUGE)
    doc = yaml.safe_load(PROGRAM.read_text())
    stop = dict(doc["touches"][0], preload_mm=7.0, same_contact=True)
    doc["touches"] = [doc["touches"][0], stop, *doc["touches"][1:11],
                      {"face": "plate", "at_mm": [100, 50], "tilt_deg": 10, "spin_deg": 20},
                      {"face": "angle_a", "at_mm": [0, 0], "tilt_deg": 5}]
    prog = tmp_path / "p.yaml"
    prog.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp_path / "p_comp.yaml"
    assert main(["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
                 "--program", str(prog), "--gauge", str(GAUGE), "--out", str(out)]) == 0
    before = load_program(prog, nominal, gauge)
    after = load_program(out, cal, gauge)
    assert len(after) == len(before) == 14
    assert after.contacts() == before.contacts() and after.contacts()[1] == 0
    text = out.read_text()
    assert "does not pin the base frame" in text and "at_mm" not in text
    assert len(yaml.safe_load(text)["touches"]) == 14
    for b, a in zip(before, after, strict=True):
        assert a.face == b.face and a.preload == pytest.approx(b.preload, abs=1e-12)
        assert [v.tolist() for v in a.via] == [v.tolist() for v in b.via]
        for attr in ("q_touch", "q_standoff", "q_end", "q_lift", "q_measure"):
            qb, qa = getattr(b, attr)[None], getattr(a, attr)[None]
            want, got = tool_frames(nominal, qb), tool_frames(cal, qa)
            assert np.linalg.norm(got[0, :3, 3] - want[0, :3, 3]) < 1e-6, attr
            assert _angle(got[:, :3, :3], want[:, :3, :3])[0] < 1e-6, attr
        assert np.max(np.abs(a.q_touch - b.q_touch)) > 1e-4     # it was corrected


# ---------------------------------------------------------------- bad input


def _one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str
                     ) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def test_predict_refuses_bad_input_in_one_line_and_writes_nothing(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    nom_path = str(robots[0])
    q = np.degrees(_poses(robots[2], 2, 9))
    good = [[f"j{k}", *q[k]] for k in range(2)]
    out = tmp_path / "p.csv"
    cases = {
        "unknown.csv": (["sample_id", *Q, "speed"], [[*r, 1] for r in good],
                        ("unknown.csv line 1", "'speed'", "unknown column")),
        "unit.csv": (["sample_id", "q1_rad", *Q[1:]], good, ("unit.csv line 1", "'q1_rad'")),
        "missing.csv": (["sample_id", *Q[:5]], [r[:6] for r in good],
                        ("missing.csv line 1", "missing column(s) q6_deg")),
        "nan.csv": (["sample_id", *Q], [good[0], [*good[1][:3], "nan", *good[1][4:]]],
                    ("nan.csv line 3, column q3_deg", "finite")),
        "range.csv": (["sample_id", *Q, "reading_mm"], [[*good[0], 2.0], [*good[1], 50.0]],
                      ("range.csv line 3, column reading_mm", "outside the indicator's range")),
        "limit.csv": (["sample_id", *Q], [good[0], [*good[1][:2], 175.0, *good[1][3:]]],
                      ("limit.csv line 3, column q2_deg", "joint limit")),
        "twice.csv": (["sample_id", *Q], [good[0], good[0]],
                      ("twice.csv line 3, column sample_id", "more than once")),
    }
    for name, (header, rows, needles) in cases.items():
        j = _write(tmp_path / name, header, rows)
        _one_line_exit_2(capsys, ["predict", "--robot", nom_path, "--joints", str(j), "--out",
                                  str(out)], *needles)
        assert not out.exists()
    j = _write(tmp_path / "ok.csv", ["sample_id", *Q], good)
    out.write_text("recorded\n")
    _one_line_exit_2(capsys, ["predict", "--robot", nom_path, "--joints", str(j), "--out",
                              str(out)], "exists", "--overwrite")
    assert out.read_text() == "recorded\n"
    assert main(["predict", "--robot", nom_path, "--joints", str(j), "--out", str(out),
                 "--overwrite"]) == 0
    _one_line_exit_2(capsys, ["predict", "--robot", nom_path, "--joints", str(j), "--out",
                              str(j / "p.csv")], "is a file, so no folder")
    _one_line_exit_2(capsys, ["predict", "--robot", nom_path, "--joints", str(j), "--out",
                              str(tmp_path)], "is a directory")
    _one_line_exit_2(capsys, ["predict", "--robot", nom_path, "--joints", str(j), "--out",
                              str(j)], "is an input")
    assert main(["predict", "--robot", nom_path, "--joints", str(j), "--out",
                 str(tmp_path / "new" / "p.csv")]) == 0          # a new folder is made


def test_compensate_refuses_bad_input_in_one_line_and_writes_nothing(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    nom_path, cal_path, nominal, _ = robots
    base = ["compensate", "--robot", str(cal_path), "--nominal", str(nom_path)]
    out = tmp_path / "out.csv"
    j = _joints_csv(tmp_path / "j.csv", _poses(nominal, 3, 10))
    # a robot YAML without the calibration block (here: the nominal itself)
    _one_line_exit_2(capsys, ["compensate", "--robot", str(nom_path), "--nominal",
                              str(nom_path), "--joints", str(j), "--out", str(out)],
                     "no calibration: block", str(nom_path))
    _, frames = _nice_frames(nominal, 2, 11)
    quat = _quat_by_hand(frames[0][:3, :3])
    pos = frames[0][:3, 3] * 1e3
    head = ["sample_id", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz"]
    cases = {
        "unit.csv": (head, [["a", *pos, *quat], ["b", *pos, *(quat * 1.001)]],
                     ("unit.csv line 3 (sample b)", "norm 1.001", "unit quaternion")),
        "nan.csv": (head, [["a", *pos, "NaN", *quat[1:]]], ("nan.csv line 2, column qw",
                                                            "finite")),
        "cols.csv": (["sample_id", "x_m", *head[2:]], [["a", *pos, *quat]],
                     ("cols.csv line 1", "'x_m'")),
        "short.csv": (head[:7], [["a", *pos, *quat[:3]]], ("short.csv line 1",
                                                           "missing column(s) qz")),
    }
    for name, (header, rows, needles) in cases.items():
        x = _write(tmp_path / name, header, rows)
        _one_line_exit_2(capsys, [*base, "--poses", str(x), "--out", str(out)], *needles)
        assert not out.exists()
    bad_j = _write(tmp_path / "bad_j.csv", ["sample_id", *Q, "x_mm"],
                   [["a", *np.zeros(6), 1.0]])
    _one_line_exit_2(capsys, [*base, "--joints", str(bad_j), "--out", str(out)],
                     "bad_j.csv line 1", "'x_mm'")
    # a reading the indicator cannot show is refused, as predict does (it was passed
    # through to OUT unchecked)
    far = _write(tmp_path / "far.csv", ["sample_id", *Q, "reading_mm"],
                 [["a", *np.degrees(_poses(nominal, 1, 12)[0]), 20.0]])
    _one_line_exit_2(capsys, [*base, "--joints", str(far), "--out", str(out)],
                     "far.csv line 2, column reading_mm", "outside the indicator's range")
    assert not out.exists()
    _one_line_exit_2(capsys, [*base, "--program", str(PROGRAM), "--out", str(out)],
                     "--gauge")
    _one_line_exit_2(capsys, [*base, "--joints", str(j), "--out", str(j)], "is an input")
    assert not out.exists()
    out.write_text("recorded\n")
    _one_line_exit_2(capsys, [*base, "--joints", str(j), "--out", str(out)], "exists",
                     "--overwrite")
    assert out.read_text() == "recorded\n"


def test_help_states_the_frame_question_and_the_conventions(
        capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["compensate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "does not pin the base frame" in text and "Hamilton, scalar first" in text
    assert "exit status 3" in text
    with pytest.raises(SystemExit):
        main(["predict", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "Hamilton, scalar first" in text and "base frame" in text


def test_the_help_lists_every_status_a_row_can_get(
        capsys: pytest.CaptureFixture[str]) -> None:
    """The description's list of statuses named ok / unreachable / outside joint limits
    only; --poses --configuration gives a fourth, 'not in configuration'. And the
    --near-deg help says the reference's configuration is taken where the pose has it
    inside the limits (not merely where it has one)."""
    from rig.compensate import OK, OTHER_CONFIGURATION, OUTSIDE, UNREACHABLE

    with pytest.raises(SystemExit):
        main(["compensate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    description = text[text.index("Correct joint targets"):text.index("options:")]
    listed = description[description.index("a status"):]
    for status in (OK, UNREACHABLE, OUTSIDE, OTHER_CONFIGURATION):
        assert status in listed, (status, listed)
    start = text.index("--near-deg Q Q Q Q Q Q with --poses")
    near = text[start:text.index("--out OUT", start)]
    assert "inside the joint limits" in near, near


def test_the_benchmark_runs_on_20_poses() -> None:
    spec = importlib.util.spec_from_file_location(
        "bench_compensate", ROOT / "benchmarks" / "bench_compensate.py")
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = bench          # its dataclass looks its module up
    try:
        spec.loader.exec_module(bench)
    finally:
        del sys.modules[spec.name]
    result = bench.measure(n_poses=20, runs=1)
    assert result.n_poses == 20 and result.batched_s > 0 and result.loop_s > 0
    assert result.ok_batched == result.ok_loop >= 18
    assert result.max_q_difference_rad < 1e-9
    assert result.configurations is None
    # --cartesian: the tool frames from scratch, a row's answer its own; the counts add
    # up, and most answers are in the zero pose's configuration
    cart = bench.measure(n_poses=20, runs=1, cartesian=True)
    assert cart.ok_batched == cart.ok_loop >= 18 and cart.max_q_difference_rad == 0.0
    assert cart.configurations is not None
    assert sum(g for g, _ in cart.configurations.values()) == 20
    assert sum(m for _, m in cart.configurations.values()) == 20
    assert cart.configurations["front up noflip"][0] >= 15


def test_a_program_touch_out_of_limits_is_named_and_the_refusal_to_load_too(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A calibrated YAML whose joint limit lies between a touch's nominal and corrected
    angle: that touch is named (which of its poses, the joint, its limit), the program
    is still written with the status in its comment, the loader's refusal of it on the
    calibrated robot is named too, exit 3."""
    nom_path, _, nominal, cal = _robots(tmp_path, compliant=False)
    gauge = load_gauge(GAUGE)
    doc = yaml.safe_load(PROGRAM.read_text())
    doc["touches"] = doc["touches"][:3]
    prog = tmp_path / "p.yaml"
    prog.write_text(yaml.safe_dump(doc, sort_keys=False))
    q = load_program(prog, nominal, gauge).touches[1].q_touch
    dq = compensate_joints(cal, nominal, q[None]).q[0] - q
    j = int(np.argmax(np.abs(dq)))
    limits = cal.joint_limits.copy()
    limits[j, 1 if dq[j] > 0 else 0] = q[j] + 0.5 * dq[j]
    narrow = tmp_path / "cal_narrow.yaml"
    save_robot(replace(cal, joint_limits=limits), narrow, calibration={"method": "lm"})
    out = tmp_path / "p_comp.yaml"
    rc = main(["compensate", "--robot", str(narrow), "--nominal", str(nom_path),
               "--program", str(prog), "--gauge", str(GAUGE), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 3, err
    line = next(ln for ln in err.splitlines() if "touches[1]" in ln and "touch pose" in ln)
    assert "outside joint limits" in line and f"q{j + 1} " in line
    assert "does not load on the calibrated robot" in err
    comments = [ln.split("#", 1)[1] for ln in out.read_text().splitlines()
                if ln.startswith("- ")]
    assert len(comments) == 3 and "touches[1]: outside joint limits" in comments[1]


def test_a_calibration_of_another_robot_or_nominal_is_refused_or_flagged(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Compensating targets of one robot with another robot's calibration moves the arm
    by the difference of the two robots, not by a calibration: a --robot of another
    name than --nominal, or a link 300 mm longer, is one line and exit 2; a --nominal
    that is not the file the fit started from (its sha256 in the calibration: block) but
    the same robot is compensated with a one-line warning naming both."""
    from calib.io import sha256_file

    nom_path, _, nominal, cal = robots
    j = _joints_csv(tmp_path / "j.csv", _poses(nominal, 3, 10))
    out = tmp_path / "out.csv"
    other = tmp_path / "other.yaml"
    save_robot(replace(cal, name="other_arm"), other, calibration={"method": "lm"})
    _one_line_exit_2(capsys, ["compensate", "--robot", str(other), "--nominal",
                              str(nom_path), "--joints", str(j), "--out", str(out)],
                     str(other), "'other_arm'", "'hsr_jr680'")
    far = tmp_path / "far.yaml"
    kin = cal.kin_vector()
    kin[7] += 0.3                               # a2 300 mm longer: another arm
    save_robot(cal.with_kin_vector(kin), far, calibration={"method": "lm"})
    _one_line_exit_2(capsys, ["compensate", "--robot", str(far), "--nominal",
                              str(nom_path), "--joints", str(j), "--out", str(out)],
                     str(far), "a2 is +", "beyond the 20 mm", "not a calibration of")
    assert not out.exists()
    cal_path = tmp_path / "cal.yaml"
    save_robot(cal, cal_path, calibration={"method": "lm",
                                           "nominal_robot_sha256": "0" * 64})
    assert main(["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
                 "--joints", str(j), "--out", str(out)]) == 0
    warning = capsys.readouterr().err.strip().splitlines()
    assert len(warning) == 1, warning
    assert str(nom_path) in warning[0] and sha256_file(nom_path)[:12] in warning[0]
    assert "0" * 12 in warning[0]
    assert out.exists()
    save_robot(cal, cal_path, calibration={"method": "lm",
                                           "nominal_robot_sha256": sha256_file(nom_path)})
    assert main(["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
                 "--joints", str(j), "--out", str(out), "--overwrite"]) == 0
    assert capsys.readouterr().err == ""


def test_an_empty_out_is_named_as_empty_not_as_a_directory(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """``--out ""`` (an unset shell variable) is refused as an empty path, for predict
    and compensate alike (Path('') is '.', which said 'is a directory')."""
    nom_path, cal_path, nominal, _ = robots
    j = str(_joints_csv(tmp_path / "j.csv", _poses(nominal, 2, 12)))
    for argv in (["predict", "--robot", str(nom_path), "--joints", j],
                 ["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
                  "--joints", j]):
        line = _one_line_exit_2(capsys, [*argv, "--out", ""], "--out", "empty path")
        assert "directory" not in line, line


def test_angles_that_look_like_radians_get_a_warning(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Radians written in the q*_deg columns are inside every joint limit, so nothing
    refuses them: a J.csv whose angles all lie within +-2 pi (degrees!) while the poses
    differ gets one warning line naming the file (predict and compensate), the result
    still written, exit 0; real angles get none."""
    nom_path, cal_path, nominal, _ = robots
    q = _poses(nominal, 4, 13)
    rad = _write(tmp_path / "rad.csv", ["sample_id", *Q],
                 [[f"r{k}", *(repr(float(v)) for v in q[k])] for k in range(4)])
    deg = _joints_csv(tmp_path / "deg.csv", q)
    for argv in (["predict", "--robot", str(nom_path)],
                 ["compensate", "--robot", str(cal_path), "--nominal", str(nom_path)]):
        for name, path, warned in (("rad", rad, True), ("deg", deg, False)):
            out = tmp_path / f"{argv[0]}_{name}.csv"
            assert main([*argv, "--joints", str(path), "--out", str(out)]) == 0
            err = capsys.readouterr().err.strip().splitlines()
            assert out.exists()
            if warned:
                assert len(err) == 1 and str(rad) in err[0] and "radians" in err[0], err
            else:
                assert err == [], err


def test_poses_that_look_like_metres_get_a_warning(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Metres written in the x_mm..z_mm columns put every target within a few mm of the
    base origin, inside the robot's base, and the IK still 'reaches' them (the arm
    folded onto itself): X.csv whose positions all lie within 10 mm of the origin gets
    one warning line naming the file; real poses get none."""
    nom_path, cal_path, nominal, _ = robots
    _, frames = _nice_frames(nominal, 3, 14)
    head = ["sample_id", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz"]
    base = ["compensate", "--robot", str(cal_path), "--nominal", str(nom_path)]
    for name, scale, warned in (("m", 1.0, True), ("mm", 1e3, False)):
        x = _write(tmp_path / f"{name}.csv", head,
                   [[f"p{k}", *(f[:3, 3] * scale), *_quat_by_hand(f[:3, :3])]
                    for k, f in enumerate(frames)])
        main([*base, "--poses", str(x), "--out", str(tmp_path / f"out_{name}.csv")])
        err = [ln for ln in capsys.readouterr().err.splitlines() if "warning" in ln]
        if warned:
            assert len(err) == 1 and str(x) in err[0] and "metres" in err[0], err
        else:
            assert err == [], err


def test_a_large_file_is_solved_in_chunks_with_progress(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """A file of more rows than rig.compensate.CHUNK_ROWS (100,000 poses took 80 s in
    silence and 0.8 GB) is solved chunk by chunk, one progress line on stderr per
    chunk, with the same result as in one batch (--joints and --poses)."""
    import rig.compensate as rc

    nom_path, cal_path, nominal, _ = robots
    q, frames = _nice_frames(nominal, 25, 15)
    j = _joints_csv(tmp_path / "j.csv", q)
    x = _write(tmp_path / "x.csv", ["sample_id", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz"],
               [[f"p{k}", *(f[:3, 3] * 1e3), *_quat_by_hand(f[:3, :3])]
                for k, f in enumerate(frames)])
    base = ["compensate", "--robot", str(cal_path), "--nominal", str(nom_path)]
    for flag, path in (("--joints", j), ("--poses", x)):
        whole = tmp_path / f"whole{flag}.csv"
        assert main([*base, flag, str(path), "--out", str(whole)]) == 0
        assert capsys.readouterr().err == ""
        monkeypatch.setattr(rc, "CHUNK_ROWS", 10)
        chunked = tmp_path / f"chunked{flag}.csv"
        assert main([*base, flag, str(path), "--out", str(chunked)]) == 0
        monkeypatch.undo()
        err = capsys.readouterr().err.strip().splitlines()
        assert [ln.split(": ")[-1] for ln in err] == [f"{k} of 25 rows solved"
                                                      for k in (10, 20, 25)], err
        _, rows_w = _read(whole)
        _, rows_c = _read(chunked)
        assert [r["status"] for r in rows_c] == ["ok"] * 25
        assert np.allclose(_col(rows_c, Q), _col(rows_w, Q), atol=1e-6)


def test_poses_get_the_configuration_asked_for_or_are_named_not_in_it(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """``--configuration back``: a pose in reach of the back shoulder is solved in it;
    one 2.06 m out in front is not (out of the back shoulder's reach): its row is ``not
    in configuration``, named on stderr with the configuration it is reached in, and the
    run exits 3. ``--near-deg`` picks the turn of q6. The configuration column says each
    answer's."""
    nom_path, cal_path, nominal, cal = robots
    q = np.radians([[150.0, -30.0, 20.0, 10.0, 30.0, 40.0],     # reaches back-up too
                    [0.0, 60.0, -60.0, 0.0, 20.0, 0.0]])       # front only
    from calib.model import quaternions

    frames = tool_frames(nominal, q)
    x = _write(tmp_path / "x.csv", ["sample_id", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy",
                                    "qz"],
               [[f"p{k}", *(f[:3, 3] * 1e3), *quaternions(f[None, :3, :3])[0]]
                for k, f in enumerate(frames)])
    base = ["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
            "--poses", str(x)]
    out = tmp_path / "q.csv"
    rc = main([*base, "--configuration", "back", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 3, err
    _, rows = _read(out)
    assert [r["status"] for r in rows] == ["ok", "not in configuration"]
    words = [r["configuration"] for r in rows]
    assert words[0].startswith("back ") and words[1].startswith("front ")
    assert words == describe(configuration(cal, np.radians(_col(rows, Q))))
    named = [ln for ln in err.splitlines() if "(sample p1)" in ln]
    assert len(named) == 1 and "not in configuration back: no solution in it found" in \
        named[0] and f"reached in {words[1]}" in named[0], err
    got = tool_frames(cal, np.radians(_col(rows, Q)))
    assert np.max(np.linalg.norm(got[:, :3, 3] - frames[:, :3, 3], axis=1)) < 1e-6
    # the same run without the requirement: both ok, front (the zero pose's)
    out2 = tmp_path / "q2.csv"
    assert main([*base, "--out", str(out2)]) == 0
    assert [r["configuration"].split()[0] for r in _read(out2)[1]] == ["front", "front"]
    # --near-deg with q6 a turn away: the same arm, q6 360 deg on
    out3 = tmp_path / "q3.csv"
    q6 = float(_col(_read(out2)[1], Q)[0, 5])
    assert main([*base, "--near-deg", "0", "0", "0", "0", "0",
                 str(q6 - 360.0 if q6 > 0 else q6 + 360.0), "--out", str(out3)]) == 0
    got6 = float(_col(_read(out3)[1], Q)[0, 5])
    assert abs(abs(got6 - q6) - 360.0) < 1e-6


def test_a_pose_reached_only_in_another_configuration_outside_the_limits_is_not_in_it(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """README: with --configuration 'a row reached only in another is not in
    configuration, named on stderr with the configuration it is reached in'. A pose 2 m
    out in front at q1 = 175 deg (past its 170 deg limit) is out of the back shoulder's
    reach and reached front only, outside the limits: it was 'outside joint limits',
    the line naming q1 only, as if a back solution were just past a limit. It is 'not
    in configuration', one line naming the configuration it is reached in and the joint
    that is out."""
    from calib.model import quaternions

    nom_path, cal_path, nominal, _ = robots
    frames = tool_frames(nominal, np.radians([[175.0, 60.0, -60.0, 0.0, 20.0, 0.0]]))
    x = _write(tmp_path / "x.csv", ["sample_id", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy",
                                    "qz"],
               [["far", *(frames[0, :3, 3] * 1e3), *quaternions(frames[:, :3, :3])[0]]])
    out = tmp_path / "q.csv"
    rc = main(["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
               "--poses", str(x), "--configuration", "back", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 3, err
    rows = _read(out)[1]
    assert rows[0]["configuration"].startswith("front ")
    assert rows[0]["status"] == "not in configuration"
    named = [ln for ln in err.splitlines() if "(sample far)" in ln]
    assert len(named) == 1, err
    assert "not in configuration back: no solution in it found" in named[0]
    assert f"reached in {rows[0]['configuration']}" in named[0]
    assert "q1 " in named[0] and "outside its limit [-170, 170] deg" in named[0], named


def test_a_bad_configuration_is_one_line_and_exit_2(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    nom_path, cal_path, nominal, _ = robots
    base = ["compensate", "--robot", str(cal_path), "--nominal", str(nom_path)]
    x = _poses_csv(tmp_path / "x.csv", _nice_frames(nominal, 2, 11)[1])
    j = _joints_csv(tmp_path / "j.csv", _poses(nominal, 2, 10))
    out = tmp_path / "out.csv"
    _one_line_exit_2(capsys, [*base, "--poses", str(x), "--configuration", "front,left",
                              "--out", str(out)], "--configuration", "'left'",
                     "front/back, up/down, noflip/flip")
    _one_line_exit_2(capsys, [*base, "--poses", str(x), "--configuration", "up,down",
                              "--out", str(out)], "the elbow is given twice")
    _one_line_exit_2(capsys, [*base, "--joints", str(j), "--configuration", "up",
                              "--out", str(out)], "--configuration applies to --poses only")
    _one_line_exit_2(capsys, [*base, "--joints", str(j), "--near-deg", *["0"] * 6,
                              "--out", str(out)], "--near-deg applies to --poses only")
    assert not out.exists()


def test_a_near_deg_that_is_not_finite_is_one_line_and_exit_2(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """--near-deg nan (or inf, or 1e400) was taken: nan made ok rows unreachable (the
    reference's configuration all -1, its distances nan), inf put q1 at -680 deg, outside
    its limits with a turn inside them, on every row, exit 3. It is bad input: one line
    naming the option and the value, exit 2, nothing written; compensate_poses refuses
    a near that is not finite too."""
    from calib.model import compensate_poses

    nom_path, cal_path, nominal, cal = robots
    x = _poses_csv(tmp_path / "x.csv", _nice_frames(nominal, 2, 11)[1])
    out = tmp_path / "out.csv"
    base = ["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
            "--poses", str(x), "--out", str(out)]
    for bad in ("nan", "inf", "1e400"):
        try:
            rc = main([*base, "--near-deg", "0", bad, "0", "0", "0", "0"])
        except SystemExit as stop:          # argparse's own errors
            rc = int(stop.code or 0)
        lines = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(lines) == 1, lines
        assert "--near-deg" in lines[0] and repr(bad) in lines[0] and "not finite" in \
            lines[0], lines
        assert not out.exists()
    with pytest.raises(ValueError, match="near"):
        compensate_poses(cal, nominal, tool_frames(nominal, np.zeros((1, 6))),
                         near=np.array([0.0, np.nan, 0.0, 0.0, 0.0, 0.0]))


def test_a_near_deg_outside_the_joint_limits_is_one_line_and_exit_2(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """A reference pose the arm cannot take was taken: --near-deg with q6 1e300 deg put
    q6 of an ok row at -211.7 deg instead of the 148.3 deg nearer it (every turn equally
    far in floating point, the first inside the limits won), and so large a distance
    swamped the ranking of compensate_poses (ok before outside the limits before another
    configuration; no longer, test_a_near_far_from_every_answer_does_not_outweigh_the_ranking).
    The reference is a pose of the arm: outside the calibrated robot's
    joint limits it is bad input, one line naming the joint and its limit, exit 2,
    nothing written."""
    nom_path, cal_path, nominal, _ = robots
    x = _poses_csv(tmp_path / "x.csv", _nice_frames(nominal, 2, 11)[1])
    out = tmp_path / "out.csv"
    base = ["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
            "--poses", str(x), "--out", str(out)]
    for q6, shown in (("1e300", "1e+300"), ("360.5", "360.5")):
        _one_line_exit_2(capsys, [*base, "--near-deg", "0", "0", "0", "0", "0", q6],
                         "--near-deg", f"q6 {shown} deg", "[-360, 360] deg")
        assert not out.exists()
    assert main([*base, "--near-deg", "0", "0", "0", "0", "0", "360"]) == 0


def test_an_angle_further_off_than_a_calibration_moves_it_is_refused(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """README: compensate refuses a calibrated YAML whose 'link or angle [is] further off
    than a calibration may move it: 20 mm, 2 deg'. The link case is tested above; here
    alpha3 2.5 deg off is one line naming it and the 2 deg bound, 1.5 deg is compensated,
    and theta3 written -179.5 deg for the nominal's 180 is 0.5 deg off, not 359.5."""
    nom_path, _, nominal, _ = robots
    j = _joints_csv(tmp_path / "j.csv", _poses(nominal, 3, 10))
    out = tmp_path / "out.csv"
    i_alpha3, i_theta3 = KIN_NAMES.index("alpha3"), KIN_NAMES.index("theta3")
    assert np.isclose(nominal.kin_vector()[i_theta3], np.pi)

    def calibrated(index: int, value_deg: float, name: str) -> Path:
        kin = nominal.kin_vector()
        kin[index] = np.radians(value_deg)
        path = tmp_path / name
        save_robot(nominal.with_kin_vector(kin), path, calibration={"method": "lm"})
        return path

    alpha3 = float(np.degrees(nominal.kin_vector()[i_alpha3]))
    far = calibrated(i_alpha3, alpha3 + 2.5, "far.yaml")
    _one_line_exit_2(capsys, ["compensate", "--robot", str(far), "--nominal", str(nom_path),
                              "--joints", str(j), "--out", str(out)],
                     str(far), "alpha3 is +2.5 deg", "beyond the 2 deg",
                     "not a calibration of")
    assert not out.exists()
    near = calibrated(i_alpha3, alpha3 + 1.5, "near.yaml")
    assert main(["compensate", "--robot", str(near), "--nominal", str(nom_path),
                 "--joints", str(j), "--out", str(out)]) == 0, capsys.readouterr().err
    wrapped = calibrated(i_theta3, -179.5, "wrapped.yaml")
    assert main(["compensate", "--robot", str(wrapped), "--nominal", str(nom_path),
                 "--joints", str(j), "--out", str(out), "--overwrite"]) == 0, \
        capsys.readouterr().err


def test_a_pose_out_of_reach_is_unreachable_whatever_configuration_is_asked_for(
        robots: tuple[Path, Path, Robot, Robot], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """A tool pose 300 mm beyond one the arm reaches is reached in no configuration: with
    ``--configuration back`` its row is ``unreachable`` (not ``not in configuration``: the
    stalled answer's configuration means nothing), named so on stderr with its residual,
    and the answer written is the candidate of least residual (under the 300 mm of the
    reachable pose's tool frame; the worst candidates miss by about 700 mm)."""
    nom_path, cal_path, nominal, _ = robots
    frames = tool_frames(nominal, np.radians([[0.0, 60.0, -60.0, 0.0, 20.0, 0.0]]))
    frames[0, 0, 3] += 0.300
    x = _poses_csv(tmp_path / "x.csv", frames)
    out = tmp_path / "q.csv"
    rc = main(["compensate", "--robot", str(cal_path), "--nominal", str(nom_path),
               "--poses", str(x), "--configuration", "back", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 3, err
    row = _read(out)[1][0]
    assert row["status"] == "unreachable", row
    assert 0.0 < float(row["residual_mm"]) < 300.0, row
    named = [ln for ln in err.splitlines() if "(sample x000)" in ln]
    assert len(named) == 1 and ": unreachable: residual " in named[0], err
