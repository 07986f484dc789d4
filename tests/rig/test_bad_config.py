"""Acceptance 5 of issue 6: a bad rig or program is one line naming what was expected
and where, exit status 2, before any device is opened or any motion."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from calib.errors import ConfigError
from calib.gauge import load_gauge
from calib.robot import load_robot
from rig.program import generate_program, save_program
from tests.conftest import GAUGES, ROBOT, ROOT, forbid

spec = importlib.util.spec_from_file_location("jog_and_measure",
                                              ROOT / "scripts" / "jog_and_measure.py")
assert spec is not None and spec.loader is not None
jam = importlib.util.module_from_spec(spec)
spec.loader.exec_module(jam)


def _rig(tmp: Path, edit: Any) -> Path:
    data = yaml.safe_load((ROOT / "configs" / "rigs" / "twin.yaml").read_text())
    for key in ("robot", "gauge", "profile"):
        data["twin"][key] = str(ROOT / data["twin"][key])
    edit(data)
    path = tmp / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _no_devices(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    import rig.runner

    return forbid(monkeypatch, rig.runner, "rig_devices", "devices")


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["limits"].pop("speed_deg_s"), "speed_deg_s"),
    (lambda d: d["limits"].update(speed_rad_s=d["limits"].pop("speed_deg_s")), "speed_deg_s"),
    (lambda d: d.pop("indicator"), "indicator"),
])
def test_bad_rig_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                             monkeypatch: pytest.MonkeyPatch, edit: Any, match: str) -> None:
    opened = _no_devices(monkeypatch)
    rc = jam.main(["--rig", str(_rig(tmp_path, edit)), "--touches", "60",
                   "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and match in err, err
    assert "rig.yaml" in err and not opened
    assert not (tmp_path / "o" / "session.sqlite").exists()


def test_unknown_backend_fails_before_motion(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    rc = jam.main(["--rig", str(_rig(tmp_path, lambda d: d["robot"].update(driver="kuka"))),
                   "--touches", "60", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "kuka" in err and "known" in err, err
    assert not (tmp_path / "o" / "session.sqlite").exists()  # no session file left behind


def _program(tmp: Path, edit: Any) -> Path:
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    path = save_program(generate_program(nominal, gauge, 4, seed=1, per_face=20),
                        tmp / "p.yaml")
    data = yaml.safe_load(path.read_text())
    edit(data["touches"])
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("edit, match", [
    (lambda t: t[2].update(q_deg=[0, 0, 0, 0, 0, 0]), "touches[2]: not a touch of face"),
    (lambda t: t[1]["q_deg"].__setitem__(4, 170.0), "q5 170 deg is outside the joint limits"),
    (lambda t: t[0].update(face="side"), "unknown face 'side'"),
    (lambda t: t[1].update(face="Plate"), "did you mean 'plate'? face ids are case-sensitive"),
    (lambda t: t[3].update(preload_mm=11.0), "preload_mm 11.0 is outside the window 3-8 mm"),
    # the value as given, not rounded into the window by the message's format
    (lambda t: t[3].update(preload_mm=2.9999999), "preload_mm 2.9999999 is outside"),
    (lambda t: t[0].update(q_rad=[0] * 6), "q_rad"),
])
def test_unreachable_or_wrong_program_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        edit: Any, match: str) -> None:
    opened = _no_devices(monkeypatch)
    rc = jam.main(["--rig", str(ROOT / "configs" / "rigs" / "twin.yaml"), "--program",
                   str(_program(tmp_path, edit)), "--force", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and match in err and "p.yaml" in err, err
    assert not opened


def test_a_program_touch_outside_the_workspace_box_is_refused_before_any_device_opens(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """README (Sessions, Programs): every entry is checked before any motion, the
    workspace among the checks; the first bad one is one line naming it, its index and
    face. A rig whose limits.workspace_mm floor is at z = 750 mm (the faces are at 400)
    refuses the program's first touch when the program loads, not at its first move."""
    opened = _no_devices(monkeypatch)
    rig = _rig(tmp_path, lambda d: d["limits"].update(
        workspace_mm={"min": [300, -1200, 750], "max": [2600, 1200, 2600]}))
    prog = _program(tmp_path, lambda t: None)
    first = yaml.safe_load(prog.read_text())["touches"][0]["face"]
    rc = jam.main(["--rig", str(rig), "--program", str(prog), "--force",
                   "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert f"p.yaml: touches[0] (face {first}): unreachable: outside the workspace" in err, err
    assert not opened and not (tmp_path / "o" / "session.sqlite").exists()


def test_too_small_a_program_is_refused_before_motion(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    opened = _no_devices(monkeypatch)
    rc = jam.main(["--rig", str(ROOT / "configs" / "rigs" / "twin.yaml"), "--program",
                   str(_program(tmp_path, lambda t: None)), "--out", str(tmp_path / "o")])
    cap = capsys.readouterr()
    assert rc == 2 and "refused" in cap.out and "--force" in cap.out and not opened
    err = cap.err.strip().splitlines()   # and one line on stderr saying why
    assert len(err) == 1 and err[0].startswith("jog_and_measure: error: program refused"), err
    assert "--force" in err[0]


@pytest.mark.parametrize("gauge_name, program_name", [
    ("plate_block_angles", "jr680_plate_block_angles_80"),
    ("two_stations", "jr680_two_stations_80")])
def test_the_shipped_program_passes_its_check(gauge_name: str, program_name: str) -> None:
    """Each shipped program with its gauge (the two-station one is the twin rig's):
    planned within the twin rig's workspace box, it passes the check."""
    from rich.console import Console

    from rig.config import load_rig
    from rig.runner import plan

    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / f"{gauge_name}.yaml")
    console = Console(file=open("/dev/null", "w"))
    p = plan(nominal, gauge, console=console,
             workspace=load_rig(ROOT / "configs" / "rigs" / "twin.yaml").workspace,
             program_path=ROOT / "configs" / "programs" / f"{program_name}.yaml")
    assert not p.refused and len(p.program) == 80
    assert {t.face for t in p.program} == set(gauge.ids)
    # Issue 11 item 13: the figures the check prints, against an independent count: the
    # rank of the program's rows by central differences (tests.conftest.fd_rows), and
    # the three combinations along the tool axis known to be free whatever the touches
    # (theta6 spins the ball on its own axis; d6 and tool_length, a6 and tool_x move the
    # ball along the same lines), which must change no residual and be named
    from calib.problem import Problem
    from tests.conftest import fd_rows

    prob = Problem(nominal, gauge, p.program.samples())
    names = list(prob.space.free_names)
    j = fd_rows(prob, prob.space.nominal)
    sv = np.linalg.svd(j / np.linalg.norm(j, axis=0).clip(1e-300), compute_uv=False)
    rank = int(np.sum(sv > 1e-6 * sv[0]))
    assert sv[rank - 1] > 1e-4 * sv[0] and (rank == len(sv) or sv[rank] < 1e-9 * sv[0]), sv
    assert p.lines[0].startswith(f"program: 80 touches; {rank} of {len(names)} "), p.lines
    unident = next(ln for ln in p.lines if ln.startswith("not identifiable"))
    listed = unident.split(": ", 1)[1].split("; ")
    assert len(listed) == len(names) - rank, (listed, rank)
    sig = prob.space.sigma[prob.space.free_index]
    for combo, terms in (("theta6", {"theta6": 1}), ("d6 - tool_length",
                         {"d6": 1, "tool_length": -1}), ("a6 - tool_x", {"a6": 1, "tool_x": -1})):
        dz = np.zeros(len(names))
        for name, sign in terms.items():
            dz[names.index(name)] = sign / sig[names.index(name)]
        assert np.linalg.norm(j @ dz) < 1e-9 * np.linalg.norm(j, 2) * np.linalg.norm(dz), combo
        assert combo in listed, (combo, listed)
    # the plunger's travel varies the stylus length: the indicator gain separates
    assert not any("indicator_gain" in c for c in listed), listed
    predicted = [ln for ln in p.lines if ln.startswith("predicted")]
    assert predicted and float(predicted[0].split(":")[1].split("mm")[0]) < 0.02


def test_touch_targets_in_a_program_are_solved_on_the_nominal_model(tmp_path: Path) -> None:
    from calib.kinematics import stylus
    from rig.program import load_program

    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    doc = {"touches": [{"face": "plate", "at_mm": [-100, 50], "tilt_deg": 20,
                        "azimuth_deg": 90, "spin_deg": 30, "preload_mm": 5},
                       {"face": "angle_a", "at_mm": [0, 0]}]}
    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump(doc))
    prog = load_program(path, nominal, gauge)
    face = gauge.faces[gauge.index("plate")]
    ball = stylus(nominal.kin_vector(), prog.touches[0].q_touch[None], np.zeros(1))[0]
    want = face.point - 0.1 * face.u + 0.05 * face.v + nominal.tool.ball_radius * face.normal
    np.testing.assert_allclose(ball, want, atol=1e-6)
    assert prog.touches[0].preload == pytest.approx(0.005)
    for edit, match in (({"at_mm": [0, 0], "q_deg": [0] * 6}, "either q_deg"),
                        ({"at_mm": [5000, 0]}, "no joint configuration"),
                        ({"at_mm": [0, 0], "tilt_deg": 89}, "near the fixture")):
        doc = {"touches": [{"face": "plate", **edit}]}
        path.write_text(yaml.safe_dump(doc))
        with pytest.raises(ConfigError, match=match):
            load_program(path, nominal, gauge)


def test_a_wrong_case_face_in_a_program_names_its_line(tmp_path: Path) -> None:
    from rig.program import load_program

    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    path = _program(tmp_path, lambda t: t[1].update(face="Plate"))
    line = 1 + next(i for i, text in enumerate(path.read_text().splitlines())
                    if "face: Plate" in text)
    with pytest.raises(ConfigError, match=rf"p\.yaml line {line}: touches\[1\]: .*'plate'"):
        load_program(path, nominal, gauge)


def test_a_touch_target_far_out_of_reach_is_one_line_without_numpy_warnings(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``at_mm: [1e300, 0]``: the IK's one line, and no RuntimeWarning of numpy's
    overflow besides (two warning lines went to stderr before the error)."""
    import warnings

    opened = _no_devices(monkeypatch)
    def edit(t: Any) -> None:
        t[0].pop("q_deg")
        t[0].update(at_mm=[1.0e300, 0.0])

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        rc = jam.main(["--rig", str(ROOT / "configs" / "rigs" / "twin.yaml"), "--program",
                       str(_program(tmp_path, edit)), "--force", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "touches[0]" in err, err
    assert not [w for w in seen if issubclass(w.category, RuntimeWarning)], seen
    assert not opened


def test_a_schema_error_in_a_list_entry_names_the_entry(tmp_path: Path) -> None:
    """An error inside a program touch names the touch's face beside its line, and one
    inside a gauge face names the face's id (they named only the line and the index):
    a q_deg of 5 values, a preload written ``yes``, a gauge face with an unknown key."""
    from rig.program import load_program

    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    path = _program(tmp_path, lambda t: t[2].update(q_deg=t[2]["q_deg"][:5]))
    face = yaml.safe_load(path.read_text())["touches"][2]["face"]
    with pytest.raises(ConfigError, match=rf"p\.yaml line \d+ \(face {face}\): "
                                          r"touches\[2\]\.q_deg: List should have at least 6"):
        load_program(path, nominal, gauge)
    path = _program(tmp_path, lambda t: t[3].update(preload_mm=True))
    face = yaml.safe_load(path.read_text())["touches"][3]["face"]
    with pytest.raises(ConfigError, match=rf"line \d+ \(face {face}\): touches\[3\]\."
                                          r"preload_mm: expected a finite number"):
        load_program(path, nominal, gauge)
    text = (GAUGES / "plate_block_angles.yaml").read_text()
    bad = tmp_path / "g.yaml"
    bad.write_text(text.replace("  - id: angle_a\n", "  - id: angle_a\n    colour: red\n"))
    with pytest.raises(ConfigError, match=r"g\.yaml line \d+ \(id angle_a\): faces\[2\]\."
                                          r"colour: unknown key"):
        load_gauge(bad)


@pytest.mark.parametrize("fid, shown", [
    ("pla\nte\x1b[31m", r"'pla\nte\x1b[31m'"),          # a line break, a terminal escape
    ("x" * 5000, "x" * 40 + "..."),                       # cut, not 5000 characters twice
])
def test_an_entry_name_in_an_error_is_one_short_line(tmp_path: Path, fid: str,
                                                     shown: str) -> None:
    """The entry's name beside the line is shown escaped when it holds a line break or
    another invisible character, and cut when long: the error stays one line on a
    terminal (a face id ``"pla\\nte\\e[31m"`` split the message in two and turned the
    terminal red; a 5000-character id made a 5 kB line)."""
    bad = tmp_path / "g.yaml"
    bad.write_text(yaml.safe_dump({"name": "g", "faces": [
        {"id": fid, "normal": [0, 0, 1], "point_mm": [1400, 0, 400], "colour": "red"}]}))
    with pytest.raises(ConfigError) as err:
        load_gauge(bad)
    msg = str(err.value)
    assert msg.isprintable() and len(msg) < 300, msg
    assert f"(id {shown}): faces[0].colour: unknown key" in msg, msg


def test_an_entry_is_named_by_its_own_list_key(tmp_path: Path) -> None:
    """A gauge face is named by its id, whatever other keys it holds: one with a stray
    ``face: top`` (the key a program touch is named by) was named "(face top)" in the
    very error that refused that key."""
    bad = tmp_path / "g.yaml"
    bad.write_text(yaml.safe_dump({"name": "g", "faces": [
        {"id": "plate", "face": "top", "normal": [0, 0, 1], "point_mm": [1400, 0, 400]}]}))
    with pytest.raises(ConfigError, match=r"g\.yaml line \d+ \(id plate\): faces\[0\]\.face: "
                                          "unknown key 'face'"):
        load_gauge(bad)
