#!/usr/bin/env python3
"""The README's main job: a full session on the MuJoCo twin, then the calibration.

1. the twin rig (``configs/rigs/twin.yaml``: JR680, plate + gauge block + two angle
   plates, the ``default`` twin profile with sag, scatter, noise, outliers);
2. a pose program planned on the NOMINAL model (touches spread over every face);
3. the session: approach, settle, record — every touch committed to
   ``<out>/session.sqlite`` before it is counted (``--resume`` continues a session);
4. export ``samples.csv`` (with a seeded held-out split) and the twin's truth;
5. the seven estimators side by side with the true 3-D error: ``comparison.md``,
   ``report.json``, ``robot_calibrated.yaml`` and ``calibration.rrd`` (the session
   itself is in ``session.rrd`` beside it).

    ./run demo [--touches 100] [--out out/demo] [--seed 1] [--resume]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from calib import __version__
from calib.gauge import load_gauge
from calib.robot import load_robot
from rig.cli import main as dialcal
from rig.config import load_rig
from rig.devices import rig_devices
from rig.rerun_session import SessionLogger, chained
from rig.session import Session, generate_program
from rig.store import SessionStore, TouchRecord

ROOT = Path(__file__).resolve().parents[1]
console = Console(highlight=False)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "out" / "demo"), help="output folder")
    ap.add_argument("--touches", type=int, default=100, help="touches in the program")
    ap.add_argument("--seed", type=int, default=1, help="seed of the program and the split")
    ap.add_argument("--rig", default=str(ROOT / "configs" / "rigs" / "twin.yaml"))
    ap.add_argument("--resume", action="store_true",
                    help="continue the session in <out>/session.sqlite")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rig = load_rig(args.rig)
    assert rig.twin is not None, "the main job needs a rig with a twin: key"
    robot_path = ROOT / rig.twin["robot"]
    gauge_path = ROOT / rig.twin["gauge"]
    nominal, gauge = load_robot(robot_path), load_gauge(gauge_path)
    db = out / "session.sqlite"
    if db.exists() and not args.resume:
        db.unlink()
    program = generate_program(nominal, gauge, args.touches, seed=args.seed)
    store = SessionStore(db, meta={"software": f"dialcal {__version__}", "rig": rig.text,
                                   "program_seed": args.seed, "touches": len(program)})
    console.print(f"[bold]dialcal session on the twin[/bold]: {len(program)} touches on "
                  f"{', '.join(gauge.ids)}; store {db}")
    t0 = time.perf_counter()
    with rig_devices(rig) as dev, Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
            TimeElapsedColumn(), console=console) as bar:
        task = bar.add_task("touches", total=len(program), completed=len(store.done()))

        def progress(rec: TouchRecord) -> None:
            bar.update(task, advance=1, description=f"touch {rec.program_index:3d} "
                       f"{rec.face:9s} {rec.status}")

        logger = SessionLogger(out / "session.rrd", nominal, gauge)
        session = Session(dev.indicator, dev.robot, program, store,
                          speed=rig.limits.speed_max, progress=chained(progress, logger))
        counts = session.run()
        logger.close()
        assert dev.truth_writer is not None
        truth_robot = dev.truth_writer(out)
        sim_time = dev.robot.clock()
    wall = time.perf_counter() - t0
    console.print(f"session: {counts} in {sim_time:.0f} s of simulated cell time "
                  f"({wall:.1f} s wall)")
    n_ok = counts.get("ok", 0)
    samples = store.export_samples(out / "samples.csv", n_test=max(10, n_ok // 4),
                                   seed=args.seed)
    store.close()
    console.print(f"exported {len(samples)} touches to {out / 'samples.csv'}; "
                  f"truth (evaluation only) in {truth_robot}\n")
    return dialcal(["compare", "--robot", str(robot_path), "--gauge", str(gauge_path),
                    "--samples", str(out / "samples.csv"), "--truth", str(truth_robot),
                    "--out", str(out)])


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
