"""Issue 10 item 12: relative paths resolve against the caller's directory.

``./run`` and the scripts are started from a temporary directory (a subprocess, as a
user types them elsewhere): a relative ``--samples``, ``--robot`` or ``--out`` is the
caller's, the output lands there and nothing lands in the repository; the repository's
own default configs are still found.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

from calib.gauge import load_gauge
from calib.robot import load_robot
from rig.program import generate_program, save_program
from tests.conftest import GAUGES, ROBOT, ROOT


def _call(cwd: Path, *cmd: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, COLUMNS="120")
    env.pop("PYTHONPATH", None)
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


def test_run_resolves_relative_paths_against_the_callers_directory(tmp_path: Path) -> None:
    out = f"relout-{uuid.uuid4().hex[:8]}"   # a name nothing else uses, here or in ROOT
    shutil.copy(ROBOT, tmp_path / "robot.yaml")
    shutil.copy(GAUGES / "single_face.yaml", tmp_path / "gauge.yaml")
    run = str(ROOT / "run")
    try:
        r = _call(tmp_path, run, "synth", "--robot", "robot.yaml", "--gauge", "gauge.yaml",
                  "--out", out, "--n-train", "40", "--n-test", "10")
        assert r.returncode == 0, r.stderr[-2000:]
        assert (tmp_path / out / "samples.csv").is_file()
        assert not (ROOT / out).exists()
        r = _call(tmp_path, run, "check", "--robot", "robot.yaml", "--gauge", "gauge.yaml",
                  "--samples", f"{out}/samples.csv")
        assert r.returncode == 0, r.stderr[-2000:]
        assert "identifiable" in r.stdout.lower(), r.stdout[-2000:]
    finally:
        shutil.rmtree(ROOT / out, ignore_errors=True)   # what the old ./run left there


def test_session_script_paths_given_are_the_callers_defaults_the_repos(
        tmp_path: Path) -> None:
    """jog_and_measure from elsewhere: a given ``--robot`` that is not in the caller's
    directory is refused (it used to fall back silently to the repository's file); the
    rig's own robot and gauge are found in the repository; ``--out`` and ``--program``
    are the caller's."""
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    save_program(generate_program(nominal, gauge, 2, seed=6, per_face=30),
                 tmp_path / "prog.yaml")
    script = [sys.executable, str(ROOT / "scripts" / "jog_and_measure.py"),
              "--rig", str(ROOT / "configs" / "rigs" / "twin.yaml")]
    r = _call(tmp_path, *script, "--robot", "configs/robots/hsr_jr680.yaml",
              "--program", "prog.yaml", "--force", "--out", "given")
    assert r.returncode == 2, r.stdout[-2000:]
    assert r.stderr.count("\n") == 1 and "configs/robots/hsr_jr680.yaml" in r.stderr
    assert not (tmp_path / "given").exists()
    r = _call(tmp_path, *script, "--program", "prog.yaml", "--force", "--out", "relsess")
    assert r.returncode == 0, (r.stdout + r.stderr)[-2000:]
    assert (tmp_path / "relsess" / "session.sqlite").is_file()
    assert (tmp_path / "relsess" / "session.rrd").is_file()
