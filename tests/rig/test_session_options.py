"""Issue 10 (hostile tester, second round): the scripts' options, the program schema and
the printed hints.

- D1: no option error, refused program or crash before the session deletes or moves
  any file of an earlier session in ``--out`` (``--overwrite`` moves them only once the
  run goes ahead), in both scripts.
- T4 / T6: ``--seed``, ``--touches`` and ``--viewer`` are checked by argparse, before any
  file, planning or device: one line, exit 2.
- T6: a recording that cannot be made leaves no half-made session blocking the next run.
- U1: the hints name a command that works from anywhere (the repository's ``run``),
  never ``dialcal`` (on no PATH) or ``.venv/bin/dialcal`` (only from the repository).
- Program schema: ``tilt_deg`` in [0, 90), finite numbers, plain numbers in messages,
  an empty program file named as such.
"""

from __future__ import annotations

import hashlib
import shlex
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from calib.errors import ConfigError, DialcalError
from calib.gauge import load_gauge
from calib.robot import load_robot
from rig.cli import CompareResult
from rig.config import load_rig
from rig.program import load_program
from tests.conftest import GAUGES, ROBOT, ROOT, forbid
from tests.rig.test_bad_config import _no_devices, jam
from tests.rig.test_session_safety import demo

RIG = ROOT / "configs" / "rigs" / "twin.yaml"
#: a one-touch program (a touch target on the plate) the twin makes in a few seconds
ONE_TOUCH = {"touches": [{"face": "plate", "at_mm": [-100, 50], "tilt_deg": 20,
                          "azimuth_deg": 90, "spin_deg": 30}]}


def _digest(folder: Path) -> dict[str, str]:
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(folder.iterdir())}


def _old_session(tmp_path: Path) -> Path:
    """A folder holding what an earlier main job left (dummy contents)."""
    out = tmp_path / "F"
    out.mkdir()
    for name in (*demo.OUTPUTS, "notes.txt"):
        (out / name).write_text(f"earlier {name}\n")
    return out


def _main(script: str, argv: list[str]) -> int:
    if script == "jog_and_measure":
        return int(jam.main(["--rig", str(RIG), *argv]))
    return int(demo.main(argv))


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def no_planning(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Fails the test if a program is generated (or a device opened)."""
    import rig.runner

    return forbid(monkeypatch, rig.runner, "generate_program", "planning",
                  calls=_no_devices(monkeypatch))


@pytest.mark.parametrize("script, argv, expected", [
    *((s, a, e) for s in ("jog_and_measure", "simulate_session") for a, e in (
        (["--seed", "-1"], "argument --seed: expected a whole number >= 0, got -1"),
        (["--touches", "0"], "argument --touches: expected a whole number >= 1, got 0"),
        (["--touches", "-5"], "argument --touches: expected a whole number >= 1, got -5"),
        (["--touches", "many"], "argument --touches: expected a whole number >= 1"),
        (["--stops", "0"], "argument --stops: expected a whole number >= 1, got 0"),
        (["--stops", "21"], "argument --stops: expected stops per contact from 1 to 20, "
                            "got 21"),
    )),
    ("simulate_session", ["--tilt-max-deg", "90"],
     "argument --tilt-max-deg: expected a tilt in degrees in [0, 80], got 90"),
    ("simulate_session", ["--configurations", "0"],
     "argument --configurations: expected a whole number >= 1, got 0"),
    ("simulate_session", ["--candidates-per-face", "0"],
     "argument --candidates-per-face: expected a whole number >= 1, got 0"),
    ("jog_and_measure", ["--viewer", "notaurl"],
     "argument --viewer: expected a Rerun viewer URL rerun+http://host:port/proxy"),
    ("jog_and_measure", ["--viewer", "rerun+http://127.0.0.1:9876"],
     "argument --viewer: expected a Rerun viewer URL"),
])
@pytest.mark.parametrize("overwrite", [False, True], ids=["", "overwrite"])
def test_bad_option_values_are_one_line_before_anything(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], no_planning: list[str],
        script: str, argv: list[str], expected: str, overwrite: bool) -> None:
    """T4, T6, D1: ``--seed -1`` used to crash with numpy's ValueError after planning,
    ``--touches 0`` to plan and then blame "program line 2", ``--viewer notaurl`` to
    crash after the session file was made. Now argparse refuses each in one line,
    exit 2, before any file is touched (an earlier session's files in --out stay as
    they were, even with --overwrite), anything planned or any device opened."""
    out = _old_session(tmp_path)
    before = _digest(out)
    with pytest.raises(SystemExit) as info:
        _main(script, ["--out", str(out), *argv] + (["--overwrite"] if overwrite else []))
    line = _one_line(capsys.readouterr().err)
    assert info.value.code == 2 and expected in line, line
    assert _digest(out) == before and not no_planning


def test_the_main_jobs_candidate_options_reach_the_program_generator(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
        ) -> None:
    """Issue 12 (c3 study): ``--tilt-max-deg``, ``--candidates-per-face`` and
    ``--configurations`` are the candidate set the main job's program is designed from;
    each reaches :func:`rig.program.generate_program` (defaults: 40 deg, 150, 1). So do
    the touch count and the stops per contact (defaults 800 and 10, README "Quick
    start") and the rig's speed and acceleration limits, which the travel is timed on."""
    import rig.runner

    seen: list[dict[str, Any]] = []

    def stop(*a: Any, **k: Any) -> None:
        seen.append({**k, "n_touches": a[2]})
        raise ConfigError("stopped after planning was asked for")

    monkeypatch.setattr(rig.runner, "generate_program", stop)
    base = ["--out", str(tmp_path / "o")]
    assert demo.main(base) == 2
    assert demo.main([*base, "--tilt-max-deg", "30", "--candidates-per-face", "60",
                      "--configurations", "3"]) == 2
    pick = [{k: s[k] for k in ("tilt_max_deg", "per_face", "configurations")} for s in seen]
    assert pick == [{"tilt_max_deg": 40.0, "per_face": 150, "configurations": 1},
                    {"tilt_max_deg": 30.0, "per_face": 60, "configurations": 3}]
    assert [(s["n_touches"], s["stops"]) for s in seen] == [(800, 10), (800, 10)]
    assert demo.main([*base, "--touches", "37", "--stops", "3"]) == 2
    assert (seen[-1]["n_touches"], seen[-1]["stops"]) == (37, 3)
    limits = load_rig(ROOT / "configs" / "rigs" / "twin.yaml").limits
    assert limits is not None
    speed, accel = seen[0]["motion"]
    assert np.array_equal(speed, limits.speed_max) and np.array_equal(accel, limits.accel_max)
    assert "stopped after planning was asked for" in capsys.readouterr().err


@pytest.fixture
def small_planning(monkeypatch: pytest.MonkeyPatch) -> None:
    """Generated programs from 20 candidates a face (fast; too few touches are refused
    by the program check all the same)."""
    import rig.runner

    real = rig.runner.generate_program
    monkeypatch.setattr(rig.runner, "generate_program",
                        lambda *a, **k: real(*a, **{**k, "per_face": 20}))


@pytest.mark.parametrize("script", ["jog_and_measure", "simulate_session"])
def test_a_refused_or_failing_overwrite_run_keeps_the_old_files(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        small_planning: None, script: str) -> None:
    """D1: ``--overwrite`` with a program the check refuses (3 touches), or a crash
    while planning, leaves an earlier session's files in place, unmoved (they used to
    be moved aside, and on older code deleted, before the program was planned)."""
    _no_devices(monkeypatch)
    out = _old_session(tmp_path)
    before = _digest(out)
    assert _main(script, ["--out", str(out), "--touches", "3", "--overwrite"]) == 2
    assert "refused" in capsys.readouterr().out
    assert _digest(out) == before

    import rig.runner

    def crash(*_a: Any, **_k: Any) -> Any:
        raise RuntimeError("a bug while planning")

    monkeypatch.setattr(rig.runner, "generate_program", crash)
    with pytest.raises(RuntimeError, match="a bug while planning"):
        _main(script, ["--out", str(out), "--touches", "40", "--overwrite"])
    assert _digest(out) == before


def test_a_failed_recording_leaves_no_half_made_session(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """T6: when the live recording cannot be made (here: Rerun raises RuntimeError, as
    it did for ``--viewer notaurl``), the session file this run had just made is gone
    again, so the next run into the folder is not refused ("a session file exists
    already"). U1: jog's closing hints name the repository's ``run``, not ``dialcal``."""
    import rerun

    program = tmp_path / "one.yaml"
    program.write_text(yaml.safe_dump(ONE_TOUCH))
    out = tmp_path / "o"
    argv = ["--program", str(program), "--force", "--out", str(out)]

    def no_recording(*_a: Any, **_k: Any) -> Any:
        raise RuntimeError("the viewer connection failed")

    with monkeypatch.context() as m:
        m.setattr(rerun, "RecordingStream", no_recording)
        with pytest.raises(RuntimeError, match="viewer connection failed"):
            _main("jog_and_measure", argv)
    assert not out.exists() or not any(out.iterdir()), sorted(out.iterdir())
    capsys.readouterr()
    assert _main("jog_and_measure", argv) == 0
    printed = capsys.readouterr().out
    run = "./run" if Path.cwd().resolve() == ROOT else shlex.quote(str(ROOT / "run"))
    assert f"next: {run} calibrate --robot" in printed, printed
    assert f"review: {run} review {shlex.quote(str(out / 'session.rrd'))}" in printed
    assert "dialcal " not in printed.replace("dialcal main", "")


def test_the_main_jobs_summary_names_a_review_command_that_works_anywhere(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """U1: the closing summary said ``.venv/bin/dialcal review ...``, which works only
    from the repository; it names the repository's ``run`` (absolute from elsewhere)."""
    err = {"aligned_rms_mm": 0.1}
    split = {"rmse_mm": 0.01, "n": 28}
    report = {"methods": {"sckf+lm": {
        "residuals": {"before": {"test": split}, "after": {"test": split}},
        "true_error": {"test_touches": {"before": err, "after": err}},
        "predicted_error": {"test_touches": err}}}}
    demo.summary(CompareResult(0, "sckf+lm", report, {}, tmp_path), {"ok": 80}, 320.0, 30.0)
    printed = " ".join(capsys.readouterr().out.split())
    run = "./run" if Path.cwd().resolve() == ROOT else shlex.quote(str(ROOT / "run"))
    assert f"(see: {run} review {shlex.quote(str(tmp_path / 'session.rrd'))})" in printed
    assert ".venv/bin/dialcal" not in printed and "320 s of cell time" in printed


# ---------------------------------------------------------------- program schema
@pytest.mark.parametrize("edit, match", [
    ({"tilt_deg": 400}, r"line 6 \(face plate\): touches\[0\]\.tilt_deg: "
                        r".*less than 90 \(got 400\)"),
    ({"tilt_deg": 380}, r"touches\[0\]\.tilt_deg: .*less than 90"),
    ({"tilt_deg": 90}, r"touches\[0\]\.tilt_deg: .*less than 90"),
    ({"tilt_deg": -10}, r"touches\[0\]\.tilt_deg: .*greater than or equal to 0"),
    ({"tilt_deg": -20}, r"touches\[0\]\.tilt_deg: .*greater than or equal to 0"),
    ({"azimuth_deg": float("inf")}, r"touches\[0\]\.azimuth_deg: expected a finite number"),
    ({"spin_deg": float("nan")}, r"touches\[0\]\.spin_deg: expected a finite number"),
    ({"preload_mm": float("nan")}, r"touches\[0\]\.preload_mm: expected a finite number"),
    ({"lift_mm": 10}, r"touches\[0\]\.lift_mm: .*greater than or equal to 20"),
    ({"lift_mm": 0.12}, r"touches\[0\]\.lift_mm: .*greater than or equal to 20"),
    ({"lift_mm": 1200}, r"touches\[0\]\.lift_mm: .*less than or equal to 300"),
    ({"lift_mm": float("inf")}, r"touches\[0\]\.lift_mm: expected a finite number"),
    ({"at_mm": [5000, 0]}, r"touches\[0\] \(face plate\): no joint configuration .* "
                           r"reaches u, v = 5000, 0 mm \(at_mm\) with tilt 20 deg"),
])
def test_program_touch_targets_are_bounded(tmp_path: Path, edit: dict[str, Any],
                                           match: str) -> None:
    """A tilt of 400 or -20 deg was accepted (the same pose as 40 / 20 deg: at least one
    was a typo); synth refuses tilt >= 90, and so does a program now. Messages show
    plain numbers with their unit (no ``np.float64(5000.0)``)."""
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump({"touches": [{**ONE_TOUCH["touches"][0], **edit}]},
                                   sort_keys=False))
    with pytest.raises(ConfigError, match=match) as info:
        load_program(path, nominal, gauge)
    assert "np." not in str(info.value) and str(path) in str(info.value)


@pytest.mark.parametrize("text", ["", "\n\n", "# a program, to do\n"])
def test_an_empty_program_file_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        text: str) -> None:
    """An empty --program file was "expected a stored program ..., got NoneType"; it is
    named as the (empty) program file it is, in one line, exit 2."""
    path = tmp_path / "p.yaml"
    path.write_text(text)
    assert _main("jog_and_measure", ["--program", str(path), "--out", str(tmp_path / "o")]
                 ) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"{path}: the program is empty" in line and "stored" not in line, line
    assert not (tmp_path / "o").exists()
    with pytest.raises(DialcalError, match="the stored program is empty"):
        load_program("the session file", load_robot(ROBOT),
                     load_gauge(GAUGES / "plate_block_angles.yaml"), text=text,
                     what="stored program")
