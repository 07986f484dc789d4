#!/usr/bin/env python3
"""The README's main job: a full session on the MuJoCo twin, then the calibration.

1. the twin rig (``configs/rigs/twin.yaml``: JR680 with its joint compliance c2, c3
   estimated, the two-station gauge ``configs/gauges/two_stations.yaml`` (plate + gauge
   block + two angle plates on the table, a second plate + block raised on the robot's
   right), the ``default`` twin profile with sag, scatter, noise, outliers);
2. a pose program planned on the NOMINAL model by optimal design for the rig's accuracy
   workspace (candidates over every face, clear of the fixture), checked before the
   first motion;
3. the session: approach, settle, record — every touch committed to
   ``<out>/session.sqlite`` before it is counted (``--resume`` continues a session),
   logged live to ``<out>/session.rrd``;
4. export ``samples.csv`` (with a seeded held-out split) and the twin's truth;
5. the physical truth: the twin as a tracker (``rig.track``) at every touch and at the
   rig's accuracy workspace, ``truth_positions.csv``;
6. the seven estimators side by side with the true 3-D error (physical, with the
   geometric beside it): ``comparison.md``,
   ``report.json``, ``robot_calibrated.yaml`` and ``calibration.rrd``; the calibrated
   model as URDF, ``robot_calibrated.urdf`` (``dialcal export``);
7. the validation (``dialcal validate``, :func:`rig.validate.validate_on_twin`): the
   ISO 9283 cube and the accuracy workspace run with nominal and with compensated joint
   targets on the twin's tracker: ``validation.json``, ``validation.md``,
   ``validation.rrd`` (the error field to the physical truth before and after
   compensation, the cube, the figures) and the programs
   ``validation_program_nominal.csv``, ``validation_program_compensated.csv``.

    ./run demo [--touches 80] [--design aligned|D|random] [--out out/demo] [--seed 1]
               [--resume | --overwrite]

A session in ``--out`` is never deleted: a second run there is refused (``--resume`` it,
choose another ``--out``, or ``--overwrite`` to move its files aside); one held by a
running session is refused even with ``--overwrite``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape

from calib.errors import DialcalError
from calib.export import export_text
from calib.gauge import load_gauge
from calib.report import write_text
from calib.robot import load_robot
from rig.cli import COMPARE_METHOD, CompareResult, _in_range, _Parser, count, run_compare
from rig.cli import seed as seed_type
from rig.cli import stops as stops_type
from rig.config import load_rig
from rig.program import STOPS_MAX
from rig.runner import (
    DEFAULT_STOPS,
    DEFAULT_TOUCHES,
    SESSION_FILES,
    Held,
    exit_status,
    hold_session,
    interrupted_line,
    plan,
    quoted,
    resume_plan,
    run,
    run_script,
    stop_signals,
)
from rig.track import TRUTH_POSITIONS, track_for_evaluation
from rig.validate import summary_line, validate_on_twin

ROOT = Path(__file__).resolve().parents[1]
console = Console(highlight=False)


def tilt_type(text: str) -> float:
    """argparse type: the candidates' largest tilt, degrees in [0, 80] (at 90 the stylus
    would lie in the face's plane)."""
    return _in_range(text, 0.0, 80.0, "a tilt in degrees")


def main(argv: list[str]) -> int:
    # option values are checked here, before any file: one line, exit 2
    ap = _Parser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "out" / "demo"), help="output folder")
    ap.add_argument("--touches", type=count, default=DEFAULT_TOUCHES,
                    help="touches in the program (>= 1; the program check refuses too few "
                    "to identify the model)")
    ap.add_argument("--design", default="aligned", choices=["aligned", "D", "random"],
                    help="how touches are chosen from the feasible candidates")
    ap.add_argument("--design-at", default="workspace", choices=["workspace", "touches"],
                    help="where the 'aligned' design predicts the error it minimises: over "
                    "the rig's accuracy_workspace (default) or at the touch poses")
    ap.add_argument("--tilt-max-deg", type=tilt_type, default=40.0,
                    help="largest tilt of the stylus from a face's normal among the "
                    "candidate touches, degrees (0-80; on the default twin 50 and 55 "
                    "gave a larger median workspace error than 40, docs/design.md "
                    "section 10)")
    ap.add_argument("--candidates-per-face", type=count, default=150,
                    help="candidate touches drawn per gauge face for the design")
    ap.add_argument("--configurations", type=count, default=1,
                    help="offer each candidate touch in up to this many arm configurations "
                    "(the wrist flip and other IK branches)")
    ap.add_argument("--stops", type=stops_type, default=DEFAULT_STOPS,
                    help="touches per contact: the robot stops this many times at preloads "
                    f"spread over the window before it retracts (1 to {STOPS_MAX}; each "
                    "stop a touch)")
    ap.add_argument("--seed", type=seed_type, default=1,
                    help="seed of the program and the split (a whole number >= 0)")
    ap.add_argument("--rig", default=DEFAULT_RIG)
    ap.add_argument("--force", action="store_true",
                    help="run a program even if it loses identifiable parameters")
    ap.add_argument("--resume", action="store_true",
                    help="continue the session in <out>/session.sqlite (refused if another "
                    "process holds it or it was recorded on another rig or devices)")
    ap.add_argument("--overwrite", action="store_true",
                    help="a session in --out already: move its files aside "
                    "(session.<time>.sqlite ...) and start afresh")
    args = ap.parse_args(argv)
    out = Path(args.out)
    again = _resume_cmd(args)
    db: Path | None = None
    try:
        with stop_signals(), hold_session(out, resume=args.resume, overwrite=args.overwrite,
                                          resume_cmd=again, outputs=OUTPUTS,
                                          console=console) as held:
            db = held.db
            return _job(args, out, held, again)
    except DialcalError as err:  # one line, unwrapped (the robot halted if it moved)
        print(f"simulate_session: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:  # outside the touches: planning, opening, the fit
        print(f"simulate_session: {interrupted_line(err, db, again)}", file=sys.stderr)
        return exit_status(err)


def _job(args: argparse.Namespace, out: Path, held: Held, again: str) -> int:
    """The session and the calibration, with the session file held (see :func:`main`)."""
    rig = load_rig(args.rig)
    if rig.twin is None:
        raise DialcalError(f"{args.rig}: the main job needs a rig with a twin: key")
    robot_path, gauge_path = ROOT / rig.twin["robot"], ROOT / rig.twin["gauge"]
    nominal, gauge = load_robot(robot_path), load_gauge(gauge_path)
    stored, seed = None, args.seed
    if args.resume:
        stored, seed = resume_plan(held.db, rig)
    console.print("[bold]dialcal main job[/bold]: a session on the twin, then the "
                  "calibration")
    p = plan(nominal, gauge, stored=stored, touches=args.touches, design=args.design,
             seed=seed, force=args.force, workspace=rig.workspace, console=console,
             accuracy=rig.accuracy, design_at=args.design_at,
             tilt_max_deg=args.tilt_max_deg, per_face=args.candidates_per_face,
             configurations=args.configurations, stops=args.stops,
             limits=rig.limits)
    if p.refused:
        print(p.refusal("simulate_session"), file=sys.stderr)
        return 2
    held.make_room()   # --overwrite: the old files go aside only now
    result = run(rig, nominal, gauge, p, out, resume=args.resume, seed=seed,
                 console=console, resume_cmd=again)
    if result.interrupted:
        return result.status
    if result.samples is None or result.truth is None:
        console.print("[red]error:[/red] the session produced no successful touches")
        return 1
    console.print(f"exported {len(result.samples)} touches to "
                  f"{escape(str(out / 'samples.csv'))}; truth (evaluation only) in "
                  f"{escape(str(result.truth))}", soft_wrap=True)
    # the physical truth: the twin as a tracker at the touches and the accuracy workspace
    positions = track_for_evaluation(rig, nominal, gauge, result.samples,
                                     out / TRUTH_POSITIONS)
    console.print(f"physical truth (twin tracker, evaluation only) at the touches and "
                  f"{escape(rig.accuracy.describe())}: {escape(str(positions))}\n",
                  soft_wrap=True)
    cal = run_compare(robot_path, gauge_path, out / "samples.csv", out, truth=result.truth,
                      truth_positions=positions, method=COMPARE_METHOD)
    if cal.status == 0:
        # the calibrated model for other programs (dialcal export --format urdf); a
        # --resume redoes the calibration, so it replaces the URDF of the run before
        calibrated = load_robot(out / "robot_calibrated.yaml")
        write_text(out / URDF, export_text(calibrated, "urdf"))
        # the proof: the calibration compensates a program, judged on the twin's tracker
        validation = validate_on_twin(rig, calibrated, nominal, gauge, out)
        summary(cal, result.counts, result.sim_time, result.wall, validation)
    return cal.status


DEFAULT_RIG = str(ROOT / "configs" / "rigs" / "twin.yaml")
#: the calibrated model as URDF (:func:`calib.export.export_text`), beside its YAML
URDF = "robot_calibrated.urdf"

#: what the main job writes into its folder: a fresh run refuses to overwrite any of
#: them (``--overwrite`` moves them aside, never deletes); nothing else is touched
OUTPUTS = (*SESSION_FILES, TRUTH_POSITIONS, "comparison.md", "comparison.json", "report.json",
           "robot_calibrated.yaml", URDF, "calibration.rrd", "validation.json", "validation.md",
           "validation.rrd", "validation_program_nominal.csv",
           "validation_program_compensated.csv")


def _resume_cmd(args: argparse.Namespace) -> str:
    """The command that continues this session (shell-quoted), as the hints print it."""
    # ./run stays in the caller's directory, so --out as given is right from there
    words = ["demo", "--out", args.out]
    if args.rig != DEFAULT_RIG:
        words += ["--rig", args.rig]
    words += ["--resume"] + (["--force"] if args.force else [])
    return " ".join([run_script(), *(quoted(w) for w in words)])


def summary(cal: CompareResult, counts: dict[str, int], sim_time: float | None,
            wall: float, validation: dict[str, Any] | None = None) -> None:
    """The closing lines: what the session gave and what the calibration (the method
    ``cal`` was asked for) achieved, led by the accuracy over the workspace against
    the twin's physical stylus (tracker), the geometric figure (true D-H model) beside
    it; then at the held-out touch poses, then the held-out residuals; then the
    ``validation`` (:func:`rig.validate.summary_line`): the compensated program."""
    import json

    out, m = cal.out, cal.chosen
    res, true = m["residuals"], m["true_error"]["test_touches"]
    pred = m["predicted_error"]["test_touches"]
    scr = cal.report.get("screening", {})
    n_rej = len(scr.get("rejected_train", [])) + len(scr.get("rejected_test", []))
    console.rule("[bold]summary[/bold]")
    console.print(f"session: {counts.get('ok', 0)} good of {sum(counts.values())} touches "
                  f"({json.dumps(counts)}), {sim_time or 0:.0f} s of cell time, "
                  f"{wall:.0f} s wall; {n_rej} rejected as gross errors")
    geo = m.get("geometric_error", {})
    ws, ws_pred = m["true_error"].get("workspace"), m["predicted_error"].get("workspace")
    kind = str(m.get("true_error_against", "geometric")).split(":")[0]
    if ws is not None:
        a = ws["after"]
        geo_ws = geo.get("workspace", {}).get("after")
        console.print(
            f"{kind} accuracy over the workspace ({a['n']} poses, aligned): "
            f"{ws['before']['aligned_rms_mm']:.3f} mm -> {a['aligned_rms_mm']:.3f} mm RMS, "
            f"{a['aligned_max_mm']:.3f} mm max"
            + (f" (predicted {ws_pred['aligned_rms_mm']:.3f} mm)" if ws_pred else "")
            + (f"; geometric (true D-H model) {geo_ws['aligned_rms_mm']:.3f} mm RMS"
               if geo_ws and kind == "physical" else ""), soft_wrap=True)
    geo_t = geo.get("test_touches", {}).get("after")
    console.print(f"{kind} 3-D error at the held-out touch poses (aligned): "
                  f"{true['before']['aligned_rms_mm']:.3f} mm -> "
                  f"{true['after']['aligned_rms_mm']:.4f} mm RMS (predicted "
                  f"{pred['aligned_rms_mm']:.4f} mm)"
                  + (f"; geometric {geo_t['aligned_rms_mm']:.4f} mm" if geo_t else ""),
                  soft_wrap=True)
    console.print(f"held-out residual RMSE: {res['before']['test']['rmse_mm']:.4f} mm before"
                  f" -> {res['after']['test']['rmse_mm']:.4f} mm after ({cal.method.upper()}, "
                  f"{res['after']['test']['n']} touches)")
    if validation is not None:
        console.print(f"validation (compensated program on the twin's tracker): "
                      f"{summary_line(validation)}", soft_wrap=True)
    made = ("comparison.md, report.json, robot_calibrated.yaml, "
            + (f"{URDF}, calibration.rrd, validation.json, validation.md, validation.rrd, "
               "validation_program_nominal.csv, validation_program_compensated.csv"
               if validation is not None else "calibration.rrd"))
    console.print(f"files in {escape(str(out))}: session.sqlite, session.rrd, samples.csv, "
                  f"{TRUTH_POSITIONS}, {made} "
                  f"(see: {escape(run_script())} review {escape(quoted(out / 'session.rrd'))})",
                  soft_wrap=True)
    if validation is not None:
        console.print("the error field before and after compensation, in Rerun: "
                      f"{escape(run_script())} review {escape(quoted(out / 'validation.rrd'))}",
                      soft_wrap=True)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
