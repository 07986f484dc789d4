"""``dialcal validate``: the proof a user shows a colleague (issue 13 item 4).

On the twin (a rig with a ``twin:`` key)::

    dialcal validate --rig RIG.yaml --robot CAL.yaml --nominal NOM.yaml --out DIR

builds the validation program (:mod:`calib.validation`: the ISO 9283 cube, 30 cycles,
and the rig's accuracy workspace, as nominal joint targets and compensated for CAL),
measures the twin's PHYSICAL tool centre point (the stylus ball, plunger free) at both
with its tracker (:func:`rig.track.tracker`), and writes into DIR:

- ``validation_program_nominal.csv``: ``sample_id,q1_deg..q6_deg``;
- ``validation_program_compensated.csv``: the same plus ``residual_mm,residual_deg,
  status`` (``ok``, ``unreachable``, ``outside joint limits``): the format of
  ``dialcal compensate --joints`` (:mod:`rig.compensate`);
- ``validation.json`` (mm, the unit in each key) and ``validation.md``: ISO 9283 AP, RP,
  AD, RD at the cube and the RMS / max error against the nominal intent over the
  workspace, before (nominal targets) and after (compensated), raw and aligned (how the
  frames are aligned: :mod:`calib.validation`);
- ``validation.rrd``: the Rerun recording (``dialcal review``, ``rerun``): the error
  field over the workspace poses from the nominal intent to the physical stylus at the
  nominal and at the compensated targets (raw and aligned), the ISO cube's commanded
  and attained positions and the figures as bar charts, with its own blueprint
  (:func:`calib.rerun_log.write_validation_rrd`).

On hardware (no tracker) a verification session stands in::

    dialcal validate --rig RIG.yaml --robot CAL.yaml --nominal NOM.yaml --out DIR \\
        --verify-samples S.csv --gauge G.yaml [--report report.json]

S.csv holds touches of the gauge at poses not used in the fit (a samples CSV; a touch at
the joints of one of the fit's training touches is refused, :func:`require_unseen`). Each
touch's measured reading is compared with the reading the calibrated model predicts
there: the reading at which its stylus ball, at the touch's joints, lies on the touched
face as the fit placed it (the faces are in the fit's ``report.json``, default beside
CAL). Tolerance per touch: ``3 sqrt(sigma_p^2 + sigma_n^2) / |dr/dn|`` -- sigma_p the
report's predicted 3-D error at the held-out touch poses (aligned RMS; at least the
error along a face normal), sigma_n the fit's estimated residual noise, dr/dn how much
the reading changes per unit of distance along the face normal (``(1 + g) cos(tilt)``).
Written: ``verification.csv`` (each touch, measured and predicted reading, error,
tolerance, pass), ``validation.json`` and ``validation.md``. Exit status 1 when a touch
fails.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calib.clearance import Box, fixture_boxes
from calib.errors import ConfigError, DataError
from calib.gauge import Gauge, load_gauge
from calib.io import config_path, read_text, sha256_file
from calib.kinematics import N_KIN, FloatArray
from calib.poses import AccuracyWorkspace
from calib.problem import FACE_FIELDS, Problem
from calib.report import to_json
from calib.rerun_log import write_validation_rrd
from calib.robot import Robot, load_robot
from calib.samples import HELD_OUT, POSE_COLUMNS, Samples, load_samples, seeded_split
from calib.validation import Program, judge, place_cube, validation_program
from rig.calibrated import check_same_robot, require_calibrated
from rig.compensate import RESULT_COLUMNS, result_cells, statuses
from rig.config import RigConfig, load_rig
from rig.output import (
    check_written,
    output_folder,
    same_file,
    write_csv,
    write_out,
    write_together,
)

VALIDATION_FILES = ("validation.json", "validation.md", "validation_program_nominal.csv",
                    "validation_program_compensated.csv", "validation.rrd",
                    "verification.csv")
"""What ``validate`` may write into its --out folder."""
TWIN_FILES = VALIDATION_FILES[:5]
"""What the twin validation writes."""
VERIFICATION_FILES = ("validation.json", "validation.md", "verification.csv")
"""What a verification session writes."""
#: the verification tolerance in standard deviations
TOLERANCE_SIGMAS = 3.0
#: what the frames note of validation.json says
FRAMES_NOTE = ("A co-estimated fixture does not pin the base frame. 'aligned': per "
               "condition, one rigid transform (Kabsch) of the attained positions onto the "
               "targets, fitted over all validation poses (the workspace poses and each "
               "cube pose's barycentre) and applied to cube and workspace alike, as a "
               "user's work-object frame teaching would; 'raw': none.")
RP_NOTE = ("On the twin every cycle commands the same joint angles and the tracker returns "
           "the static equilibrium there, so RP and RD are zero up to floating-point "
           "rounding (~1e-12 mm): they measure the tracker's determinism, not the robot's "
           "repeatability, which needs a real tracker on a real robot.")


#: ISO 9283's cycles of the cube (``--cycles`` default)
DEFAULT_CYCLES = 30


def _rig_gauge(rig: RigConfig, gauge_path: str | Path | None) -> Gauge:
    """The fixture the workspace and cube poses keep clear of: the twin's, or --gauge when
    that holds every box of the twin's fixture where the twin has it
    (:func:`calib.clearance.fixture_boxes`: a face's slab, or a whole block where a
    ``parallel`` constraint stands it on its root face; extra faces only keep the poses
    further off). Another fixture is refused: the poses would be planned clear of boxes
    the twin's cell does not have, and not of those it has."""
    if rig.twin is None:
        if gauge_path is None:
            raise ConfigError(f"{rig.path}: twin: missing; give --gauge")
        return load_gauge(gauge_path)
    twin_path = config_path(rig.path.parent, rig.twin["gauge"])
    twin = load_gauge(twin_path)
    if gauge_path is None:
        return twin
    given = load_gauge(gauge_path)
    boxes = {b.face: b for b in fixture_boxes(given)}
    for box in fixture_boxes(twin):
        other = boxes.get(box.face)
        if other is None or not _same_box(box, other):
            how = "lacks" if other is None else "places elsewhere or shapes otherwise"
            raise ConfigError(f"--gauge {gauge_path}: the twin's fixture ({twin_path}) has "
                              f"face {box.face}, which {gauge_path} {how}; the twin "
                              "validation keeps its poses clear of the twin's own fixture: "
                              "leave --gauge out")
    return given


def _same_box(a: Box, b: Box, tol: float = 1e-6) -> bool:
    """The same solid: every corner of each box within ``tol`` m of one of the other's
    (an in-plane axis written reversed, or a normal written to more digits, is the same
    box; a moved face, another extent or a block's other depth is not)."""
    ca, cb = _corners(a), _corners(b)
    d = np.linalg.norm(ca[:, None] - cb[None], axis=2)             # (8, 8)
    return bool(d.min(axis=0).max() <= tol and d.min(axis=1).max() <= tol)


def _corners(box: Box) -> FloatArray:
    """The 8 corners (8, 3) m of a box."""
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    return np.asarray(box.centre + (signs * box.half) @ box.rot.T)


def validate_on_twin(rig: RigConfig, calibrated: Robot, nominal: Robot, gauge: Gauge,
                     out: str | Path, *, cycles: int = DEFAULT_CYCLES) -> dict[str, Any]:
    """The twin validation (see the module): program, tracker, figures; writes the
    programs, validation.json, validation.md and validation.rrd into ``out`` as one set
    (:func:`rig.output.write_together`: an interrupt leaves the previous files or none);
    returns the figures."""
    from rig.track import tracker

    boxes = fixture_boxes(gauge)
    acc = rig.accuracy
    cube = place_cube(nominal, acc.lo, acc.hi, boxes, fixture_clearance=acc.fixture_clearance)
    program = validation_program(calibrated, nominal, cube, acc.poses(nominal, boxes),
                                 cycles=cycles)
    service = tracker(rig)      # the ConfigError for a rig without a twin comes first
    with output_folder(out) as out:   # an --out that cannot exist: refused before tracking
        ball, _, _ = service.measure(np.vstack([program.q_nominal, program.compensation.q]))
        result: dict[str, Any] = {}
        write_together(out, out, lambda stage: result.update(
            _write_twin(program, acc, ball, gauge, stage)))
        return result


def _write_twin(program: Program, acc: AccuracyWorkspace, ball: FloatArray, gauge: Gauge,
                out: Path) -> dict[str, Any]:
    """The twin validation's figures from the tracked balls, written into ``out``."""
    m = len(program.sample_id)
    cube = program.cube
    result = {
        "format": "dialcal-validation", "version": 1, "mode": "twin",
        "frames": FRAMES_NOTE, "repeatability": RP_NOTE,
        "cube": {"centre_mm": (cube.centre * 1e3).tolist(), "side_mm": cube.side * 1e3,
                 "cycles": program.cycles, "tool_z_axis": cube.rotation[:, 2].tolist(),
                 "poses_mm": {f"P{k + 1}": (p * 1e3).tolist()
                              for k, p in enumerate(cube.positions)}},
        "workspace": acc.describe(),
        **judge(program, ball[:m], ball[m:]),
    }
    save_program(program, out / "validation_program_nominal.csv", compensated=False)
    save_program(program, out / "validation_program_compensated.csv", compensated=True)
    write_out(out / "validation.json", to_json(result))
    write_out(out / "validation.md", twin_markdown(result))
    write_validation_rrd(out / "validation.rrd", program, ball[:m], ball[m:], result, gauge)
    return result


def save_program(program: Program, path: str | Path, *, compensated: bool) -> None:
    """Write a program CSV (see the module), atomically: the compensated one in the
    format of ``dialcal compensate --joints`` (:data:`rig.compensate.RESULT_COLUMNS`,
    :func:`rig.compensate.statuses`, :func:`rig.compensate.result_cells`)."""
    comp = program.compensation
    q = np.degrees(comp.q if compensated else program.q_nominal)
    status = statuses(comp)
    write_csv(path, [*POSE_COLUMNS, *(RESULT_COLUMNS if compensated else ())],
              ([str(sid), *(f"{v:.9f}" for v in q[k]),
                *(result_cells(comp, k, str(status[k])) if compensated else ())]
               for k, sid in enumerate(program.sample_id)))


def summary_line(result: dict[str, Any]) -> str:
    """One line: ISO AP and AD, and the workspace RMS, before -> after (aligned)."""
    b, a = result["before"]["aligned"], result["after"]["aligned"]
    return (f"ISO 9283 cube: AP {b['cube']['ap_max_mm']:.3f} mm -> "
            f"{a['cube']['ap_max_mm']:.3f} mm, AD {b['cube']['ad_max_abs_mm']:.3f} mm -> "
            f"{a['cube']['ad_max_abs_mm']:.3f} mm (aligned; worst pose, worst pair); "
            f"workspace {a['workspace']['n']} poses: {b['workspace']['rms_mm']:.3f} mm -> "
            f"{a['workspace']['rms_mm']:.3f} mm aligned RMS "
            f"({a['workspace']['max_mm']:.3f} mm max)")


def twin_markdown(result: dict[str, Any]) -> str:
    """validation.md of a twin validation."""
    c = result["cube"]
    lines = ["# Validation on the twin (ISO 9283 and the accuracy workspace)", "",
             f"Cube: side {c['side_mm']:.1f} mm centred at "
             f"[{', '.join(f'{v:.1f}' for v in c['centre_mm'])}] mm, {c['cycles']} cycles "
             "of P1..P5. Workspace: " + result["workspace"] + ".", "",
             "| figure (mm) | before raw | before aligned | after raw | after aligned |",
             "|---|---|---|---|---|"]
    rows = [("AP, worst pose", "cube", "ap_max_mm"), ("RP, worst pose", "cube", "rp_max_mm"),
            ("|AD|, worst pair", "cube", "ad_max_abs_mm"),
            ("RD, worst pair", "cube", "rd_max_mm"),
            ("workspace RMS", "workspace", "rms_mm"), ("workspace max", "workspace", "max_mm")]
    for label, part, key in rows:
        cells = [result[cond][frame][part][key] for cond in ("before", "after")
                 for frame in ("raw", "aligned")]
        lines.append(f"| {label} | " + " | ".join(f"{v:.4g}" for v in cells) + " |")
    comp = result["compensation"]
    lines += ["", "Before: the nominal joint targets; after: compensated for the calibrated "
              f"model ({comp['rows']} rows, largest solve residual "
              f"{comp['max_position_residual_mm']:.2g} mm; failed: "
              f"{', '.join(comp['failed']) or 'none'}).", "", result["frames"], "",
              result["repeatability"], ""]
    return "\n".join(lines)


# --------------------------------------------------------------------- verification
@dataclass(frozen=True)
class Verification:
    """Measured against predicted readings (mm) of verification touches.

    Attributes:
        samples: the touches.
        predicted: (N,) mm, the calibrated model's reading at each touch's joints.
        error: (N,) mm, measured minus predicted.
        tolerance: (N,) mm, the pass band half-width.
    """

    samples: Samples
    predicted: np.ndarray
    error: np.ndarray
    tolerance: np.ndarray

    @property
    def passed(self) -> np.ndarray:
        """(N,) bool: |error| <= tolerance."""
        return np.asarray(np.abs(self.error) <= self.tolerance)


def load_fit(report_path: str | Path, calibrated: Robot, robot_path: str | Path
             ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The chosen method's entry of a fit's report.json and the report's ``inputs``,
    checked to be the fit that wrote ``calibrated`` (the samples' hash of its
    calibration block)."""
    try:
        report = json.loads(read_text(Path(report_path), "report"))
        method = report["result"]["method"]
        entry = report["methods"][method]
        inputs = report["inputs"]
        sha = inputs["samples"]["sha256"]
    except json.JSONDecodeError as err:
        raise DataError(f"{report_path}: not JSON ({err.msg}, line {err.lineno})") from err
    except (KeyError, TypeError) as err:
        what = (f"expected a JSON object, got {type(report).__name__}"
                if not isinstance(report, dict) else f"missing {err}")
        raise DataError(f"{report_path}: not a dialcal report.json ({what})") from err
    cal = calibrated.calibration or {}
    if cal.get("samples_sha256") != sha:
        raise DataError(f"{report_path}: is the report of another fit than {robot_path} "
                        "(calibration: samples_sha256 differs); give its own --report")
    return dict(entry), dict(inputs)


#: two touches at joints this close (deg, every joint) are one pose: the samples CSV
#: holds 9 decimals, and a re-touch of a pose the fit saw is no test of the model there
SAME_POSE_DEG = 1e-6


def fit_samples_file(samples_path: str | Path, inputs: dict[str, Any],
                     report_path: str | Path) -> tuple[Path | None, str]:
    """The fit's samples file, the one whose sha256 the report's ``inputs`` hold: the
    verification file itself, the path the report names, or a file of that name beside
    the report; else None and why not (for the warning)."""
    sha = str(inputs["samples"]["sha256"])
    named = Path(str(inputs["samples"].get("path", "samples.csv")))
    seen: list[Path] = []
    for cand in (Path(samples_path), named, Path(report_path).parent / named.name):
        if cand.is_file():
            if sha256_file(cand) == sha:
                return cand, ""
            seen.append(cand)
    if seen and any(c.resolve() != Path(samples_path).resolve() for c in seen):
        return None, f"{named} has changed since the fit (sha256 differs)"
    return None, f"{named} is not there"


def training_rows(fit: Samples, inputs: dict[str, Any]) -> np.ndarray:
    """(N,) bool: the rows of the fit's samples ``fit`` it was fitted to: its split
    column's ``train`` rows, else the seeded split the report's ``inputs.split`` names
    (``seeded (seed S)``, as ``dialcal calibrate`` draws it); every row when neither
    says (a row of the file is the fit's data until shown otherwise)."""
    if fit.split is not None:
        return np.asarray(fit.split == "train")
    found = re.match(r"seeded \(seed (\d+)\)", str(inputs.get("split", "")))
    if found is None:
        return np.ones(len(fit), dtype=bool)
    return np.asarray(seeded_split(len(fit), HELD_OUT, int(found.group(1)), fit.contact,
                                   None if fit.contact is None else fit.face) == "train")


def require_unseen(samples: Samples, samples_path: str | Path, robot_path: str | Path,
                   inputs: dict[str, Any], report_path: str | Path) -> None:
    """Refuse as verification touches any the fit was fitted to: a touch at the joints
    (within :data:`SAME_POSE_DEG` on every joint) of a training touch of the fit's
    samples file (:func:`fit_samples_file`, :func:`training_rows`), whatever the file's
    bytes (its line ends, blank lines, a subset of its rows, renamed ids): a DataError
    naming the file and the overlapping sample_ids. Without the fit's file only the
    whole file's sha256 can be compared: one warning line on stderr says so."""
    from scipy.spatial import cKDTree

    fit_path, why = fit_samples_file(samples_path, inputs, report_path)
    if fit_path is None:
        print(f"dialcal: warning: --verify-samples {samples_path}: its touches were not "
              f"compared with the fit's ({why}; --report {report_path} names it): only "
              "the whole file's sha256 was", file=sys.stderr)
        return
    fit = load_samples(fit_path)
    train = training_rows(fit, inputs)
    if not np.any(train):
        return
    tree = cKDTree(np.degrees(fit.q[train]))
    dist, idx = tree.query(np.degrees(samples.q), p=np.inf,
                           distance_upper_bound=SAME_POSE_DEG)
    hit = np.flatnonzero(np.isfinite(dist))
    if hit.size:
        ids = fit.sample_id[train]
        pairs = [str(samples.sample_id[k]) if samples.sample_id[k] == ids[idx[k]]
                 else f"{samples.sample_id[k]} (= {ids[idx[k]]})" for k in hit[:5]]
        more = f" and {hit.size - 5} more" if hit.size > 5 else ""
        raise DataError(f"--verify-samples {samples_path}: {hit.size} of {len(samples)} "
                        f"touches are used in the fit of {robot_path} (at the joints of "
                        f"training touches of {fit_path}): {', '.join(pairs)}{more}; a "
                        "verification needs touches not used in the fit")


def face_vector(problem: Problem, entry: dict[str, Any], report_path: str | Path
                ) -> np.ndarray:
    """The full parameter vector (SI) of ``problem`` (built on the calibrated robot):
    its kinematics and compliance as nominal, the faces as the fit placed them."""
    x = problem.space.nominal.copy()
    params = entry.get("parameters", {})
    for i in range(N_KIN, problem.i_comp):
        name = problem.space.names[i]
        field = name.split(".", 1)[1]
        assert field in FACE_FIELDS
        key = "estimate_mm" if field == "offset" else "estimate_deg"
        try:
            value = float(params[name][key])
        except (KeyError, TypeError, ValueError) as err:
            raise DataError(f"{report_path}: parameters: {name}: {key} missing; was the "
                            "fit made with this gauge?") from err
        x[i] = value / 1e3 if field == "offset" else np.radians(value)
    return x


def verify(calibrated: Robot, gauge: Gauge, samples: Samples, entry: dict[str, Any],
           report_path: str | Path) -> Verification:
    """Predicted readings of the verification ``samples`` under the calibrated model and
    the fitted faces of ``entry`` (report.json's method entry), and their tolerance."""
    problem = Problem(calibrated, gauge, samples)
    x = face_vector(problem, entry, report_path)
    r0 = problem.residuals(x)
    step = 1e-3  # the residual is linear in the reading: one difference is exact
    bumped = Samples(samples.sample_id, samples.face, samples.q, samples.reading + step)
    slope = (problem.with_samples(bumped).residuals(x) - r0) / step
    predicted = samples.reading - r0 / slope
    pred = _tolerance_term(entry, report_path, ("predicted_error", "test_touches",
                                                "aligned_rms_mm"))
    noise = (_tolerance_term(entry, report_path, ("noise_estimated_mm",), missing_ok=True)
             or _tolerance_term(entry, report_path, ("noise_assumed_mm",)))
    sigma = float(np.hypot(pred, noise))
    return Verification(samples=samples, predicted=predicted * 1e3,
                        error=(samples.reading - predicted) * 1e3,
                        tolerance=TOLERANCE_SIGMAS * sigma / np.abs(slope))


def _tolerance_term(entry: dict[str, Any], report_path: str | Path, keys: tuple[str, ...],
                    missing_ok: bool = False) -> float:
    """A figure (mm) of the report's method entry the tolerance is made of: a finite
    number >= 0, else a DataError naming the report and the key (0.0 when missing and
    ``missing_ok``)."""
    value: Any = entry
    for key in keys:
        value = value.get(key) if isinstance(value, dict) else None
    where = ".".join(keys)
    if value is None:
        if missing_ok:
            return 0.0
        raise DataError(f"{report_path}: methods.<method>.{where} missing: the tolerance "
                        "is made of it (a report.json of dialcal calibrate or compare)")
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not np.isfinite(value) or value < 0:
        raise DataError(f"{report_path}: methods.<method>.{where}: expected a length in mm "
                        f"(a finite number >= 0), got {value!r}")
    return float(value)


def save_verification(v: Verification, path: str | Path) -> None:
    """Write verification.csv, atomically."""
    s = v.samples
    q = np.degrees(s.q)
    passed = v.passed
    write_csv(path, ["sample_id", "face", *POSE_COLUMNS[1:], "reading_mm",
                     "predicted_reading_mm", "error_mm", "tolerance_mm", "pass"],
              ([str(s.sample_id[k]), str(s.face[k]), *(f"{a:.9f}" for a in q[k]),
                f"{s.reading[k] * 1e3:.6f}", f"{v.predicted[k]:.6f}", f"{v.error[k]:.6f}",
                f"{v.tolerance[k]:.6f}", "pass" if passed[k] else "FAIL"]
               for k in range(len(s))))


def verification_result(v: Verification) -> dict[str, Any]:
    """validation.json of a verification session (mm)."""
    err = v.error
    return {
        "format": "dialcal-validation", "version": 1, "mode": "verification",
        "n": len(err), "n_pass": int(v.passed.sum()), "passed": bool(np.all(v.passed)),
        "rms_error_mm": float(np.sqrt(np.mean(err**2))),
        "max_abs_error_mm": float(np.max(np.abs(err))),
        "tolerance_mm": {"min": float(v.tolerance.min()), "max": float(v.tolerance.max())},
        "tolerance": f"{TOLERANCE_SIGMAS:g} sqrt(predicted^2 + noise^2) / |dreading/dnormal|",
        "failed": [str(s) for s in v.samples.sample_id[~v.passed]],
    }


def keep_results(out: Path, names: tuple[str, ...], overwrite: bool,
                 inputs: Mapping[str, str | Path | None]) -> None:
    """Refuse, before any work, the files ``names`` the run would write into its --out
    folder (:func:`rig.output.check_written`): a DataError naming the file when it is a
    directory, one of the ``inputs`` (by flag; a link counts; with ``overwrite`` too:
    ``--overwrite --verify-samples DIR/verification.csv`` wrote the result over its own
    touches), or, without ``overwrite``, an existing file (a main job's folder holds the
    twin's validation)."""
    check_written(f"--out {out}", (out / name for name in names), inputs, overwrite,
                  "validate writes its results")


def require_nominal(nominal: Robot, nominal_path: str | Path, robot_path: str | Path
                    ) -> None:
    """Refuse a ``--nominal`` that holds a ``calibration:`` block, ``--robot`` itself (a
    link counts) or another calibration: the program would be made on a calibrated
    model and compensated for it again, a comparison of a model with itself (AP x -> x).
    A ConfigError naming --nominal, before any work."""
    if nominal.calibration is None:
        return
    same = same_file(Path(nominal_path), Path(robot_path))
    what = "is the same file as --robot" if same else "has a calibration: block"
    raise ConfigError(f"--nominal {nominal_path}: {what}, so not a nominal model; give the "
                      "robot YAML the fit started from (its calibration: block's "
                      "nominal_robot_sha256 names it)")


def run_validate(args: argparse.Namespace) -> int:
    """``dialcal validate`` (see the module)."""
    from rig.cli import console

    # an option of the other mode is a mistake to say, not to ignore
    if args.verify_samples is None and args.report is not None:
        raise ConfigError(f"--report {args.report}: the fit's report is read by a "
                          "verification session (--verify-samples); the twin validation "
                          "does not use it: leave it out")
    if args.verify_samples is not None and args.cycles is not None:
        raise ConfigError(f"--cycles {args.cycles}: the ISO 9283 cube's cycles are the twin "
                          "validation's; a verification session (--verify-samples) has none")
    rig = load_rig(args.rig)
    calibrated, nominal = load_robot(args.robot), load_robot(args.nominal)
    if calibrated.calibration is not None:    # else: require_calibrated's swapped-files hint
        require_nominal(nominal, args.nominal, args.robot)
    require_calibrated(calibrated, args.robot, "validate", nominal)
    check_same_robot(calibrated, args.robot, nominal, args.nominal)
    out = Path(args.out)
    report_path = args.report or Path(args.robot).parent / "report.json"
    from rig.track import rig_inputs

    inputs = {**rig_inputs(args.rig, rig), "--robot": args.robot, "--nominal": args.nominal,
              "--gauge": args.gauge, "--verify-samples": args.verify_samples,
              "--report": report_path if args.verify_samples is not None else None}
    keep_results(out, VERIFICATION_FILES if args.verify_samples is not None else TWIN_FILES,
                 args.overwrite, inputs)
    if args.verify_samples is None:
        if rig.twin is None:
            raise ConfigError(f"{args.rig}: twin: missing: a rig without a twin has no "
                              "tracker; give --verify-samples S.csv --gauge G.yaml (touches "
                              "not used in the fit)")
        result = validate_on_twin(rig, calibrated, nominal, _rig_gauge(rig, args.gauge), out,
                                  cycles=args.cycles or DEFAULT_CYCLES)
        console.print(summary_line(result), soft_wrap=True)
        console.print(f"wrote {out / 'validation.json'}, validation.md, validation.rrd and "
                      "the programs validation_program_nominal.csv, "
                      "validation_program_compensated.csv", soft_wrap=True)
        return 0
    if args.gauge is None:
        raise ConfigError("--verify-samples needs --gauge G.yaml (the gauge of the fit)")
    gauge = load_gauge(args.gauge)
    entry, inputs = load_fit(report_path, calibrated, args.robot)
    samples = load_samples(args.verify_samples, nominal, gauge)
    require_unseen(samples, args.verify_samples, args.robot, inputs, report_path)
    v = verify(calibrated, gauge, samples, entry, report_path)
    result = verification_result(v)

    def write(stage: Path) -> None:
        save_verification(v, stage / "verification.csv")
        write_out(stage / "validation.json", to_json(result))
        write_out(stage / "validation.md", "\n".join([
            "# Verification session", "",
            f"{result['n_pass']} of {result['n']} touches within tolerance "
            f"({result['tolerance']}, {result['tolerance_mm']['min']:.4f}.."
            f"{result['tolerance_mm']['max']:.4f} mm); measured - predicted reading: "
            f"{result['rms_error_mm']:.4f} mm RMS, {result['max_abs_error_mm']:.4f} mm max.",
            "", f"Failed: {', '.join(result['failed']) or 'none'}.", ""]))

    write_together(out, out, write)     # the three files, or none (an interrupt)
    console.print(f"verification: {result['n_pass']} of {result['n']} touches pass; "
                  f"reading error {result['rms_error_mm']:.4f} mm RMS, "
                  f"{result['max_abs_error_mm']:.4f} mm max; {out / 'verification.csv'}",
                  soft_wrap=True)
    return 0 if result["passed"] else 1


#: --cycles: ISO 9283 repeatability needs 2 cycles at least (the standard's 30 is the
#: default); 1000 (5000 cube rows, each compensated and tracked) bounds the work and the
#: memory a typing slip can ask for (1e9 cycles was 5e9 rows of program)
CYCLES_RANGE = (2, 1000)


def cycles_count(text: str) -> int:
    """argparse type of --cycles: a whole number in :data:`CYCLES_RANGE`."""
    lo, hi = CYCLES_RANGE
    expected = f"a whole number of ISO 9283 cycles in [{lo}, {hi}]"
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text}")
    return value


def add_parser(sub: Any) -> None:
    """Register ``dialcal validate``."""
    from rig.cli import out_dir

    v = sub.add_parser("validate", help="validate a calibration: ISO 9283 and workspace "
                       "accuracy on the twin, or a verification session on hardware")
    v.add_argument("--rig", required=True, help="rig YAML (with a twin: key for the tracker)")
    v.add_argument("--robot", required=True, help="calibrated robot YAML (robot_calibrated.yaml)")
    v.add_argument("--nominal", required=True, help="nominal robot YAML the program is made on")
    v.add_argument("--out", required=True, type=out_dir, help="output folder")
    v.add_argument("--cycles", type=cycles_count, default=None,
                   help=f"ISO 9283 cube cycles, {CYCLES_RANGE[0]} to {CYCLES_RANGE[1]} "
                   f"(default {DEFAULT_CYCLES}, the standard's; the twin validation only)")
    v.add_argument("--gauge", help="gauge YAML (default: the twin's; in a twin validation "
                   "it must hold the twin's faces; required with --verify-samples)")
    v.add_argument("--verify-samples", metavar="S.csv",
                   help="hardware: touches not used in the fit (samples CSV); compares "
                   "measured and predicted readings instead of tracking")
    v.add_argument("--report", help="the fit's report.json (default: beside --robot; "
                   "with --verify-samples only)")
    v.add_argument("--overwrite", action="store_true",
                   help="replace results already in --out (validation.json, ...)")
    v.set_defaults(func=run_validate)


__all__ = ["VALIDATION_FILES", "Verification", "add_parser", "run_validate", "summary_line",
           "validate_on_twin", "verify"]
