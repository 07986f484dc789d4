"""Issue 10, items 1, 3, 4, 5 (and the session parts of 11 and 15): no session is lost.

Real subprocesses on the twin (``scripts/jog_and_measure.py``, and the main job
``scripts/simulate_session.py`` where it differs), each on a small program:

- a session file is locked while a session holds it: a second session on the folder,
  even with ``--overwrite``, or a second resume of the file is refused in one line,
  exit 2, and the first session completes with its files intact;
- a fresh run never deletes or overwrites a session's files; ``--overwrite`` moves them
  aside;
- SIGTERM and SIGHUP are handled like Ctrl-C: robot halted, store and recording closed
  (the .rrd has its footer), exit 128 + signal, resumable;
- a resume with another rig, program or devices is refused naming the differing key;
  a damaged store is refused before any motion.

The in-process tests check what a subprocess cannot show: the robot stopped by any
exception leaving a session, and one-line refusals before any device opens.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import re
import shlex
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from calib.errors import DataError
from calib.gauge import load_gauge
from calib.robot import load_robot
from rig.program import generate_program, save_program
from tests.conftest import GAUGES, ROBOT, ROOT, twin_of
from tests.rig.test_bad_config import _no_devices, jam
from tests.rig.test_crash import RIG, SCRIPT, _committed, _start

DEMO = ROOT / "scripts" / "simulate_session.py"
RERUN = Path(sys.executable).with_name("rerun")


_spec = importlib.util.spec_from_file_location("simulate_session", DEMO)
assert _spec is not None and _spec.loader is not None
demo = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(demo)


@pytest.fixture(scope="module")
def programs(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """Small programs (6 and 24 touches) on the nominal model."""
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    folder = tmp_path_factory.mktemp("programs")
    return {n: save_program(generate_program(nominal, gauge, n, seed=6, per_face=30),
                            folder / f"p{n}.yaml") for n in (6, 24)}


@pytest.fixture(scope="module")
def stopped(tmp_path_factory: pytest.TempPathFactory, programs: dict[int, Path]) -> Path:
    """The folder of a 24-touch session stopped by Ctrl-C after 2 touches (tests work on
    copies: :func:`_copy`)."""
    out = tmp_path_factory.mktemp("stopped") / "s"
    rc, log = _interrupted(programs[24], out)
    assert rc == 130, log[-2000:]
    return out


def _copy(stopped: Path, dest: Path) -> Path:
    """A copy of the stopped session's folder; its session file."""
    shutil.copytree(stopped, dest)
    return dest / "session.sqlite"


def _run(*args: str, script: Path = SCRIPT, timeout: float = 120) -> tuple[int, str, str]:
    """A script to its end: status, stdout, stderr (jog_and_measure gets the twin rig)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), COLUMNS="200")
    rig = ["--rig", str(RIG)] if script == SCRIPT else []
    p = subprocess.run([sys.executable, str(script), *rig, *args], cwd=ROOT, env=env,
                       capture_output=True, timeout=timeout)
    return p.returncode, p.stdout.decode(), p.stderr.decode()


def _wait_for(db: Path, k: int, proc: subprocess.Popen[bytes], timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while _committed(db) < k:
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"no {k} touches: "
                                 f"{proc.communicate()[0].decode()[-2000:]}")
        time.sleep(0.02)


def _interrupted(prog: Path, out: Path, k: int = 2, sig: int = signal.SIGINT
                 ) -> tuple[int, str]:
    """A session in ``out`` stopped by ``sig`` once ``k`` touches are committed."""
    p = _start("--program", str(prog), "--force", "--out", str(out))
    _wait_for(out / "session.sqlite", k, p)
    p.send_signal(sig)
    return p.wait(60), p.communicate()[0].decode()


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def _digest(folder: Path) -> dict[str, str]:
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(folder.iterdir()) if f.is_file()}


# ---------------------------------------------------------------- item 1: the lock
def test_a_second_session_on_a_running_folder_is_refused(tmp_path: Path,
                                                         programs: dict[int, Path]) -> None:
    """While a session runs in X, a second jog_and_measure --out X (also with
    --overwrite) and a second main job --out X are refused in one line, exit 2; the
    first keeps its files and completes (the main job used to delete them)."""
    out = tmp_path / "X"
    db = out / "session.sqlite"
    a = _start("--program", str(programs[24]), "--force", "--out", str(out))
    _wait_for(db, 1, a)
    env = dict(os.environ, PYTHONPATH=str(ROOT), COLUMNS="200")
    seconds = [[sys.executable, str(SCRIPT), "--rig", str(RIG), "--program",
                str(programs[6]), "--force", "--out", str(out), *extra]
               for extra in ([], ["--overwrite"])]
    seconds.append([sys.executable, str(DEMO), "--out", str(out), "--touches", "6",
                    "--force"])
    bs = [subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE) for cmd in seconds]
    try:
        results = [b.communicate(timeout=60) for b in bs]
    finally:
        for b in bs:
            b.kill()
    running = a.poll() is None
    for b, (log_b, err) in zip(bs, results, strict=True):
        line = _one_line(err.decode())
        assert b.returncode == 2, line
        assert b"session on rig" not in log_b   # refused before its devices opened
        assert str(db) in line and "in use by another session" in line, line
        assert f"(process {a.pid})" in line, line
    assert running, "the first session ended before the second ones were refused"
    assert db.exists() and _committed(db) >= 1
    log = a.communicate(timeout=120)[0].decode()
    assert a.returncode == 0, log[-2000:]
    assert _committed(db) == 24
    assert (out / "samples.csv").exists() and (out / "session.rrd").exists()
    assert not (out / "session.sqlite.lock").exists()   # released with the session


def test_two_resumes_of_one_file(tmp_path: Path, stopped: Path) -> None:
    """A second --resume of a file being resumed is refused before any device opens (it
    used to move the robot, then crash with sqlite3.IntegrityError); the first ends
    with every touch exactly once."""
    db = _copy(stopped, tmp_path / "s")
    k = _committed(db)
    r1 = _start("--resume", str(db), "--force")
    _wait_for(db, k + 1, r1)
    rc, log, err = _run("--resume", str(db), "--force")
    running = r1.poll() is None
    line = _one_line(err)
    assert rc == 2 and "in use by another session" in line, line
    assert "session on rig" not in log
    assert running, "the first resume ended before the second was refused"
    log = r1.communicate(timeout=120)[0].decode()
    assert r1.returncode == 0, log[-2000:]
    con = sqlite3.connect(db)
    idx = [r[0] for r in con.execute("SELECT program_index FROM touches")]
    con.close()
    assert sorted(idx) == list(range(24))


def test_a_fresh_run_never_overwrites_a_session(tmp_path: Path, stopped: Path,
                                                programs: dict[int, Path]) -> None:
    """A session in X (here an interrupted one): a fresh run of either script into X
    is refused naming the choices, nothing in X changes; --overwrite moves the old
    files aside (renamed with a time stamp, still readable) and runs afresh."""
    out = _copy(stopped, tmp_path / "X").parent
    kept = _committed(out / "session.sqlite")
    before = _digest(out)
    rc, _, err = _run("--program", str(programs[6]), "--force", "--out", str(out))
    line = _one_line(err)
    assert rc == 2 and "exists already" in line and "--resume" in line, line
    assert "a new --out" in line and "--overwrite" in line, line
    rc, _, err = _run("--out", str(out), "--touches", "6", "--force", script=DEMO,
                      timeout=60)
    line = _one_line(err)
    assert rc == 2 and "exists already" in line and "./run demo" in line, line
    assert _digest(out) == before

    rc, log, err = _run("--program", str(programs[6]), "--force", "--out", str(out),
                        "--overwrite")
    assert rc == 0, err
    moved = sorted(out.glob("session.*.sqlite"))
    assert len(moved) == 1 and re.fullmatch(r"session\.\d{8}-\d{6}\.sqlite", moved[0].name)
    stamp = moved[0].name.split(".")[1]
    assert {"session.sqlite", "session.rrd"} <= set(before)
    for name in before:   # the -wal (if any) keeps its database's name
        stem, _, rest = name.partition(".")
        aside = out / f"{stem}.{stamp}.{rest}"
        assert hashlib.sha256(aside.read_bytes()).hexdigest() == before[name], name
    assert _committed(moved[0]) == kept and _committed(out / "session.sqlite") == 6
    assert f"moved aside: {out / 'session.sqlite'} -> {moved[0].name}" in log


# ---------------------------------------------------------------- item 4: signals
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=["TERM", "HUP"])
def test_sigterm_and_sighup_are_handled_like_ctrl_c(tmp_path: Path,
                                                    programs: dict[int, Path],
                                                    sig: signal.Signals) -> None:
    """SIGTERM / SIGHUP mid-session: the robot halted, the store and the recording
    closed (``rerun rrd verify`` finds the .rrd footer), exit 128 + signal, and the
    printed command resumes the session to its end (item 15: paths shell-quoted)."""
    out = tmp_path / "a session"   # a space: the hint must quote it
    db = out / "session.sqlite"
    rc, log = _interrupted(programs[6], out, sig=sig)
    assert rc == 128 + sig, log[-2000:]
    assert f"stopped by {sig.name}: robot halted" in log, log[-2000:]
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(out / "session.rrd")],
                            capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    assert _committed(db) >= 2
    hint = re.search(r"continue with: (.*)\)$", log, re.MULTILINE)
    assert hint is not None, log[-2000:]
    words = shlex.split(hint.group(1))
    assert words == [str(SCRIPT), "--rig", str(RIG), "--resume", str(db), "--force"]
    if sig == signal.SIGTERM:   # (resuming after a SIGHUP is the same)
        rc, _, err = _run(*words[3:])
        assert rc == 0, err
        assert _committed(db) == 6


# ------------------------------------------------------- item 3: resume checks
def _rig_copy(tmp_path: Path, old: str, new: str) -> Path:
    text = RIG.read_text()
    assert old in text
    path = tmp_path / "rig.yaml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize("edit, key", [
    (("profile: configs/twins/default.yaml", "profile: configs/twins/geometric-only.yaml"),
     "rig: twin.profile differs: stored 'configs/twins/default.yaml', "
     "now 'configs/twins/geometric-only.yaml'"),
    (("  seed: 1", "  seed: 2"), "rig: twin.seed differs: stored 1, now 2"),
], ids=["profile", "seed"])
def test_resume_on_another_rig_is_refused(tmp_path: Path, stopped: Path,
                                          edit: tuple[str, str], key: str) -> None:
    """A resume with another twin profile or seed used to mix two cells in one file."""
    db = _copy(stopped, tmp_path / "s")
    kept = _committed(db)
    rc, log, err = _run("--resume", str(db), "--force", "--rig",
                        str(_rig_copy(tmp_path, *edit)))
    line = _one_line(err)
    assert rc == 2 and key in line and str(db) in line, line
    assert "session on rig" not in log   # refused before the devices opened
    assert _committed(db) == kept


def test_resume_with_another_program_or_devices_is_refused(tmp_path: Path, stopped: Path,
                                                           programs: dict[int, Path]) -> None:
    """--program naming another program than the stored one, or devices that say they
    are not the recorded ones (here: the file says another twin seed), are refused
    naming the key, before any motion."""
    db = _copy(stopped, tmp_path / "s")
    kept = _committed(db)
    rc, _, err = _run("--resume", str(db), "--force", "--program", str(programs[6]))
    line = _one_line(err)
    assert rc == 2 and "resume refused, program: touches" in line, line
    con = sqlite3.connect(db)
    backends = json.loads(con.execute("SELECT value FROM meta WHERE key='backends'")
                          .fetchone()[0])
    backends["robot"]["details"]["seed"] = 7
    with con:
        con.execute("UPDATE meta SET value=? WHERE key='backends'", (json.dumps(backends),))
    con.close()
    rc, _, err = _run("--resume", str(db), "--force")
    line = _one_line(err)
    assert rc == 2, line
    assert "resume refused, devices: backends.robot.details.seed differs: stored 7, now 1" \
        in line, line
    assert _committed(db) == kept


def test_a_resume_runs_the_stored_program_whatever_touches_design_and_seed_say(
        tmp_path: Path, stopped: Path) -> None:
    """README (Reliability): '--touches, --design and --seed are not compared: a resume
    runs the program stored in the file' (and the seed stored with it, which draws the
    held-out split). A resume given --touches 3 --design random --seed 9 completes the
    stored 24-touch program, and its samples are split with the stored seed 1."""
    from calib.fit import held_out_count
    from rig.store import SessionStore
    from tests.rig.test_crash import _rows

    db = _copy(stopped, tmp_path / "s")
    rc, _, err = _run("--resume", str(db), "--force", "--touches", "3", "--design",
                      "random", "--seed", "9")
    assert rc == 0, err
    store = SessionStore(db)
    try:
        assert sorted(store.done()) == list(range(24))
        assert json.loads(store.meta()["seed"]) == 1
        n_test = held_out_count(store.counts()["ok"])
        for seed in (1, 9):
            store.export_samples(tmp_path / f"seed{seed}.csv", n_test=n_test, seed=seed)
    finally:
        store.close()
    split = {seed: _rows(tmp_path / f"seed{seed}.csv") for seed in (1, 9)}
    assert split[1] != split[9]          # the seed would show
    assert _rows(db.parent / "samples.csv") == split[1]


# ------------------------------------------------ item 5: damage, any exception
def test_a_damaged_store_is_refused_before_motion(tmp_path: Path, stopped: Path) -> None:
    """Garbage over a page in the middle of the file (the touches table): the resume is
    one line, exit 2, before any device opens; the file is left as it was."""
    db = _copy(stopped, tmp_path / "s")
    out = db.parent
    con = sqlite3.connect(db)
    page = int(con.execute("PRAGMA page_size").fetchone()[0])
    root = int(con.execute("SELECT rootpage FROM sqlite_master WHERE name='touches'")
               .fetchone()[0])
    n_pages = int(con.execute("PRAGMA page_count").fetchone()[0])
    con.close()
    assert not (out / "session.sqlite-wal").exists()   # all in the file itself
    assert 1 < root < n_pages, (root, n_pages)
    with db.open("r+b") as fh:
        fh.seek((root - 1) * page)
        fh.write((b"dialcal garbage " * page)[:page])
    damaged = db.read_bytes()
    rc, log, err = _run("--resume", str(db), "--force")
    line = _one_line(err)
    assert rc == 2 and str(db) in line and "damaged" in line, line
    assert "session on rig" not in log
    assert db.read_bytes() == damaged


class _Stops:
    """The twin rig's devices, with the robot's stops counted."""

    def __init__(self, dev: Any) -> None:
        self.calls: list[str] = []
        real = dev.robot.stop

        def stop() -> None:
            self.calls.append("stop")
            real()

        dev.robot.stop = stop


@pytest.mark.parametrize("failure", ["store", "progress"])
def test_any_exception_leaving_a_session_halts_the_robot(tmp_path: Path, failure: str,
                                                         monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    """A store that cannot take a touch (sqlite3.DatabaseError, as a damaged file
    gives) or a failing progress callback: the robot is stopped before the exception
    leaves the session; the store error becomes one DataError line."""
    from rig.config import load_rig
    from rig.devices import rig_devices
    from rig.session import Session
    from rig.store import SessionStore

    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    program = generate_program(nominal, gauge, 3, seed=6, per_face=30)
    rig = load_rig(RIG)
    with rig_devices(rig) as dev:
        stops = _Stops(dev)
        store = SessionStore(tmp_path / "s.sqlite")
        progress = None
        if failure == "store":
            def add(_rec: Any) -> None:
                stops.calls.append("fail")
                raise sqlite3.DatabaseError("database disk image is malformed")

            monkeypatch.setattr(store, "add", add)
            expected: type[BaseException] = DataError
        else:
            def progress(_rec: Any) -> None:
                stops.calls.append("fail")
                raise RuntimeError("a viewer went away")

            expected = RuntimeError
        s = Session(dev.indicator, dev.robot, program, store, speed=rig.limits.speed_max,
                    progress=progress)
        with pytest.raises(expected) as info:
            s.run()
        assert stops.calls == ["fail", "stop"] and not s.interrupted
        assert not twin_of(dev.robot).moving
        if failure == "store":
            assert "touch 0" in str(info.value) and "not saved" in str(info.value)


# ------------------------------------------- item 11: refusals before any device
@pytest.fixture
def no_devices(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Fails the test if the rig's devices are opened."""
    return _no_devices(monkeypatch)


def _unwritable(tmp_path: Path) -> Path:
    """A folder this process cannot create (root ignores permission bits: /sys)."""
    if os.geteuid() == 0:
        return Path("/sys/dialcal-session")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    return ro / "out"


_OUT_CASES = ["out is a file", "out under a file", "out unwritable"]


@pytest.mark.parametrize("script, case", [
    *(("jog_and_measure", c) for c in [*_OUT_CASES, "program missing", "program a folder",
                                        "program not utf-8"]),
    *(("simulate_session", c) for c in _OUT_CASES),   # the main job has no --program
])
def test_bad_out_or_program_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        no_devices: list[str], script: str,
                                        case: str) -> None:
    """--out an existing file, under a file or unwritable, --program missing, a folder
    or not UTF-8: one line naming the path, exit 2, no device opened, nothing left behind."""
    afile = tmp_path / "afile"
    afile.write_text("x")
    bad_utf8 = tmp_path / "latin1.yaml"
    bad_utf8.write_bytes("touches: []  # caf\xe9\n".encode("latin-1"))
    out, program = {
        "out is a file": (afile, None),
        "out under a file": (afile / "out", None),
        "out unwritable": (_unwritable(tmp_path), None),
        "program missing": (tmp_path / "o", tmp_path / "nope.yaml"),
        "program a folder": (tmp_path / "o", tmp_path),
        "program not utf-8": (tmp_path / "o", bad_utf8),
    }[case]
    argv = ["--out", str(out)] + (["--program", str(program)] if program else [])
    if script == "jog_and_measure":
        rc = jam.main(["--rig", str(RIG), *argv])
    else:
        rc = demo.main([*argv, "--touches", "6"])
    line = _one_line(capsys.readouterr().err)
    assert rc == 2 and str(program or out) in line, line
    assert not no_devices and not (tmp_path / "o").exists()


@pytest.mark.parametrize("script", ["jog_and_measure", "simulate_session"])
def test_ctrl_c_while_planning_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           monkeypatch: pytest.MonkeyPatch,
                                           no_devices: list[str], script: str) -> None:
    """Ctrl-C while the program is planned (before any device): one line, exit 130,
    nothing left behind (no folder, no lock)."""
    import rig.runner

    def interrupted(*_a: Any, **_k: Any) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(rig.runner, "generate_program", interrupted)
    out = tmp_path / "o"
    try:
        if script == "jog_and_measure":
            rc = jam.main(["--rig", str(RIG), "--out", str(out), "--touches", "6"])
        else:
            rc = demo.main(["--out", str(out), "--touches", "6"])
    except KeyboardInterrupt:
        pytest.fail("Ctrl-C while planning left main() as a traceback")
    line = _one_line(capsys.readouterr().err)
    assert rc == 130 and "stopped by Ctrl-C" in line and "no session" in line, line
    assert not no_devices and not out.exists()


# ------------------------------------------------- item 15: the real resume command
def test_main_job_hints_name_its_own_resume_command(tmp_path: Path, stopped: Path,
                                                    capsys: pytest.CaptureFixture[str],
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """The main job's refusal and its Ctrl-C line name ``./run demo --out <out>
    --resume`` (quoted; ``./run`` by its full path from another directory), not
    jog_and_measure's ``--resume <file>``."""
    out = _copy(stopped, tmp_path / "a demo").parent
    assert demo.main(["--out", str(out), "--force"]) == 2
    line = _one_line(capsys.readouterr().err)
    run = "./run" if Path.cwd().resolve() == ROOT else shlex.quote(str(ROOT / "run"))
    again = f"{run} demo --out {shlex.quote(str(out))} --resume --force"
    assert f"continue it with {again}, choose a new --out" in line, line

    import rig.runner

    def ctrl_c(_self: Any) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(rig.runner.Session, "run", ctrl_c)
    assert demo.main(["--out", str(out), "--resume", "--force"]) == 130
    assert f"(continue with: {again})" in capsys.readouterr().out
