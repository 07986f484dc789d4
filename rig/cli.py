"""The ``dialcal`` command: check a set-up, calibrate, make synthetic data.

User errors (bad files, impossible problems) print one line and exit with status 2;
no traceback. Set ``DIALCAL_DEBUG=1`` to see the traceback anyway. ``calibrate`` and
``compare`` exit with status 3 when the fit (compare: the ``--method`` one) is not a
usable calibration: it did not converge, or left the physical range
(:data:`calib.fit.PHYSICAL_RANGE`); then only report.json is written, no
robot_calibrated.yaml, and one line on stderr says why.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import shlex
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NoReturn

import numpy as np
import yaml
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from calib import __version__
from calib.errors import DataError, DialcalError
from calib.fit import DEFAULT_LOSS, LOSSES, ROBUST_TUNING, Fit, fit_lm, rejection
from calib.gauge import load_gauge
from calib.identifiability import Identifiability, analyse, warnings_for
from calib.objective import MapObjective
from calib.poses import workspace_poses
from calib.problem import Prior, Problem
from calib.report import (
    RESULT_FILES,
    PhysicalTruth,
    build_report,
    evaluate,
    inputs_block,
    method_entry,
    replacing,
    to_json,
    write_results,
)
from calib.robot import Robot, load_robot, save_robot
from calib.samples import (
    HELD_OUT,
    Poses,
    Samples,
    held_out,
    load_poses,
    load_samples,
    save_samples,
    seeded_split,
)

METHODS = ("lm",)
COMPARE_FILES = (*RESULT_FILES, "comparison.md", "comparison.json", "calibration.rrd")
"""What ``compare`` writes into --out."""
SYNTH_FILES = ("samples.csv", "true_robot.yaml", "true_faces.yaml")
"""What ``synth`` writes into --out."""
EXIT_REJECTED = 3
"""Exit status of a fit that is not a usable calibration (2 is bad input)."""
COMPARE_METHOD = "sckf+lm"
"""Whose result ``compare`` writes as robot_calibrated.yaml unless told otherwise."""
COMPARE_NOISE_MM = 0.005
"""The residual noise per touch all compared methods weight with by default, mm."""
DEFAULT_RTOL = 1e-6
"""Relative singular-value tolerance of the rank (see :data:`RTOL_RANGE`)."""
DEFAULT_PRIOR = {"length_mm": 1.0, "angle_deg": 0.1, "gain_ppm": 200.0}
"""Default prior sigmas: D-H and tool lengths (mm), D-H angles (deg), the gain (ppm)."""
DEFAULT_REJECT_SIGMA = 6.0
"""Default gross-error threshold of the screening, robust sigmas (0 keeps all)."""
console = Console(highlight=False)


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r} (not finite)")
    return value


def positive(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = _number(text, "a positive number")
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return value


def non_negative(text: str) -> float:
    """argparse type: a finite number >= 0."""
    value = _number(text, "a number >= 0")
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return value


def length_mm(text: str) -> float:
    """argparse type: a finite length in mm (``--tcp-mm``)."""
    return _number(text, "a length in mm")


def angle_deg(text: str) -> float:
    """argparse type: a finite angle in deg (``--near-deg``)."""
    return _number(text, "an angle in deg")


def _count(text: str, least: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= {least}, got {text!r}"
                                         ) from None
    if value < least:
        raise argparse.ArgumentTypeError(f"expected a whole number >= {least}, got {text}")
    return value


def seed(text: str) -> int:
    """argparse type: a seed, a whole number >= 0 (what numpy's generators take)."""
    return _count(text, 0)


def count(text: str) -> int:
    """argparse type: a number of touches, a whole number >= 1."""
    return _count(text, 1)


def stops(text: str) -> int:
    """argparse type: stops per contact, a whole number 1 to
    :data:`rig.program.STOPS_MAX`."""
    from rig.program import STOPS_MAX

    value = _count(text, 1)
    if value > STOPS_MAX:
        raise argparse.ArgumentTypeError(f"expected stops per contact from 1 to {STOPS_MAX}, "
                                         f"got {text}")
    return value


def _in_range(text: str, lo: float, hi: float, what: str) -> float:
    """A finite number in [lo, hi], or an ArgumentTypeError naming the range."""
    value = _number(text, f"{what} in [{lo:g}, {hi:g}]")
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"expected {what} in [{lo:g}, {hi:g}], got {text}")
    return value


RTOL_RANGE = (1e-12, 1e-2)
"""--rtol: below 1e-12 is float round-off of the scaled Jacobian (~1e-16 x its norm,
squared conditions), above 1e-2 calls directions that the data constrain to 1% of the
strongest one unidentifiable (at 0.9 the rank drops to 1)."""
NOISE_RANGE_MM = (1e-4, 1.0)
"""--noise-mm: from 0.1 um (below any dial indicator's resolution, 1 um for the finest)
to 1 mm (a 12.7 mm indicator that scatters by 1 mm measures nothing). 1e-300 overflows
the weights, 1e6 silences the data."""
PRIOR_LENGTH_RANGE_MM = (1e-3, 100.0)
"""--prior-length-mm: 1 um (tighter than any machining tolerance) to 100 mm (five times
the physical range of a length change, calib.fit.PHYSICAL_RANGE)."""
PRIOR_ANGLE_RANGE_DEG = (1e-6, 10.0)
"""--prior-angle-deg: 1e-6 deg to 10 deg (a mastering offset is hundredths of a
degree; 10 deg at 1 m reach is 170 mm at the tool)."""
PRIOR_GAIN_RANGE_PPM = (0.1, 20000.0)
"""--prior-gain-ppm: 0.1 ppm to 20000 ppm (2%, the physical range of the gain)."""


def rtol(text: str) -> float:
    """argparse type: a relative singular-value tolerance in :data:`RTOL_RANGE`."""
    return _in_range(text, *RTOL_RANGE, "a relative tolerance")


def noise_mm(text: str) -> float:
    """argparse type: a residual noise per touch, mm, in :data:`NOISE_RANGE_MM`."""
    return _in_range(text, *NOISE_RANGE_MM, "a noise in mm")


def prior_length_mm(text: str) -> float:
    """argparse type: a prior sigma of lengths, mm, in :data:`PRIOR_LENGTH_RANGE_MM`."""
    return _in_range(text, *PRIOR_LENGTH_RANGE_MM, "a prior sigma in mm")


def prior_angle_deg(text: str) -> float:
    """argparse type: a prior sigma of angles, deg, in :data:`PRIOR_ANGLE_RANGE_DEG`."""
    return _in_range(text, *PRIOR_ANGLE_RANGE_DEG, "a prior sigma in deg")


def prior_gain_ppm(text: str) -> float:
    """argparse type: a prior sigma of the gain, ppm, in :data:`PRIOR_GAIN_RANGE_PPM`."""
    return _in_range(text, *PRIOR_GAIN_RANGE_PPM, "a prior sigma in ppm")


def tilt(text: str) -> float:
    """argparse type: a tilt of the tool from a face's normal, 0 <= tilt < 90 deg."""
    value = non_negative(text)
    if not value < 90:
        raise argparse.ArgumentTypeError(f"expected a tilt in [0, 90) deg, got {text}")
    return value


def _noise(text: str) -> float | Literal["auto"]:
    if text == "auto":
        return "auto"
    try:
        return noise_mm(text)
    except argparse.ArgumentTypeError:
        lo, hi = NOISE_RANGE_MM
        raise argparse.ArgumentTypeError(
            f"expected 'auto' or a noise in mm in [{lo:g}, {hi:g}], got {text!r}") from None


def out_dir(text: str) -> Path:
    """argparse type: an output folder that is, or can be made, a writable directory
    (refused before any work: an existing file, a path under a file, no write access)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder, got an empty path (use . for "
                                         "the current folder)")
    path = Path(text)
    try:
        if path.exists() and not path.is_dir():
            raise argparse.ArgumentTypeError(f"{path} is an existing file, expected a folder")
        parent = path
        while not parent.exists():
            parent = parent.parent
    except OSError as err:    # e.g. a name longer than the file system takes
        raise argparse.ArgumentTypeError(f"{path}: cannot be a folder ({err.strerror})"
                                         ) from None
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{path}: {parent} is a file, so no folder can be "
                                         "made under it")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{path}: no write access to {parent}")
    return path


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (what was wrong and where to look), exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _split(samples: Samples, seed: int, path: str | Path = "samples"
           ) -> tuple[Samples, Samples, str]:
    if samples.split is not None:
        if not np.any(samples.split == "train"):
            raise DataError(f"{path}: no training touches: column split is 'test' on every "
                            "row (mark the touches to fit 'train', or drop the split column "
                            "for a seeded split)")
        n_test = int(np.sum(samples.split == "test"))
        return (samples.subset(samples.split == "train"), samples.subset(samples.split == "test"),
                f"split column of the samples file: {n_test} of {len(samples)} held out")
    # several stops per contact (column contact): whole contacts, a share of each face,
    # as the session export draws them, so no held-out touch has a twin in training
    split = seeded_split(len(samples), HELD_OUT, seed, samples.contact,
                         None if samples.contact is None else samples.face)
    s = samples.with_split(split)
    why = held_out(len(samples))[1] if samples.contact is None else (
        f"{int(np.sum(split == 'test'))} of {len(samples)} held out, whole contacts")
    return (s.subset(split == "train"), s.subset(split == "test"),
            f"seeded (seed {seed}): {why}")


def _screen(reject_sigma: float, loss: str, problem: Problem, test: Samples
            ) -> tuple[Problem, Samples, dict[str, Any]]:
    """Gross-error screening of the training touches (and the held-out ones against the
    screened fit); prints what was rejected and why, returns what the report keeps."""
    from calib.fit import screen_outliers

    info: dict[str, Any] = {"reject_sigma": reject_sigma, "rejected_train": [],
                            "rejected_test": []}
    if not reject_sigma or reject_sigma <= 0:
        return problem, test, info
    with console.status("screening for gross errors ..."):
        sc = screen_outliers(problem, threshold=reject_sigma, loss=loss)
    clean = problem.with_samples(sc.kept)
    info["robust_sigma_mm"] = sc.sigma_m * 1e3
    # a contact's other stops go with its worst one (no score of their own)
    info["rejected_train"] = [{"sample_id": i, "residual_mm": r,
                               "score": None if math.isnan(z) else z}
                              for i, r, z in sc.rejected]
    if len(test):
        fit = fit_lm(clean, noise="auto", loss=loss)
        r = clean.with_samples(test).residuals(fit.x)
        bad = np.abs(r) > reject_sigma * sc.sigma_m
        info["rejected_test"] = [{"sample_id": str(test.sample_id[k]),
                                  "residual_mm": float(r[k] * 1e3)} for k in np.flatnonzero(bad)]
        test = test.subset(~bad)
    for key, what in (("rejected_train", "training"), ("rejected_test", "held-out")):
        for e in info[key]:
            why = (f"over {reject_sigma:g} robust sigma ({sc.sigma_m * 1e3:.4f} mm) — a "
                   "gross error (e.g. off a face's edge)") if e.get("score", 0) is not None \
                else "a stop of the same contact as the touch rejected before it"
            console.print(f"[yellow]rejected[/yellow] {what} touch {e['sample_id']}: residual "
                          f"{e['residual_mm']:+.4f} mm, {why}")
    return clean, test, info


def print_identifiability(ident: Identifiability, warnings: list[str]) -> None:
    """Human summary of an identifiability analysis."""
    console.print(f"[bold]Identifiability[/bold] of {len(ident.names)} estimated parameters "
                  f"from {ident.n_touches} touches: rank {ident.rank} "
                  f"(relative tolerance {ident.rtol:g})")
    console.print(f"  condition number (column-scaled): {ident.condition_number:.3g}")
    o = ident.observability
    console.print(f"  observability: O1 {o['O1']:.3g}  O2 {o['O2']:.3g}  O3 {o['O3']:.3g}  "
                  f"O4 {o['O4']:.3g}")
    if ident.combinations:
        console.print("  not identifiable (held at nominal):")
        for c in ident.combinations:
            console.print(f"    - {c}")
    else:
        console.print("  every estimated parameter is identifiable")
    for w in warnings:
        console.print(f"[yellow]warning:[/yellow] {w}")


def _prior(args: argparse.Namespace) -> Prior:
    return prior_of(args.prior_length_mm, args.prior_angle_deg, args.prior_gain_ppm)


def prior_of(length_mm: float, angle_deg: float, gain_ppm: float) -> Prior:
    """The prior of the fit from its sigmas in file units: lengths in mm, angles in deg,
    the indicator gain in ppm (each > 0, else a DataError naming the option)."""
    given = {"prior_length_mm": length_mm, "prior_angle_deg": angle_deg,
             "prior_gain_ppm": gain_ppm}
    for key, value in given.items():
        if not value > 0:
            raise DataError(f"--{key.replace('_', '-')}: expected a positive number, "
                            f"got {value}")
    return Prior(length=length_mm / 1000.0, angle=float(np.radians(angle_deg)),
                 gain=gain_ppm * 1e-6)


def _load(args: argparse.Namespace) -> tuple[Robot, Any, Samples]:
    return _load_files(args.robot, args.gauge, args.samples)


def _load_files(robot_path: str | Path, gauge_path: str | Path, samples_path: str | Path
                ) -> tuple[Robot, Any, Samples]:
    robot = load_robot(robot_path)
    gauge = load_gauge(gauge_path)
    # checked against both here, where the CSV's line numbers are still known
    samples = load_samples(samples_path, robot=robot, gauge=gauge)
    return robot, gauge, samples


def _refuse_overwriting(out: str | Path, inputs: dict[str, str | Path | None],
                        outputs: Sequence[str]) -> None:
    """A DataError when an input file (--robot, --gauge, --samples, --truth) is one of
    the files the command writes into --out (resolved paths compared): the run would
    overwrite, or rename aside, its own input."""
    out = Path(out)
    # realpath, not Path.resolve: a loop of symbolic links stays a path (the loaders
    # then name it) instead of a RuntimeError traceback
    written = {os.path.realpath(out / name): name for name in outputs}
    for option, given in inputs.items():
        if given and os.path.realpath(given) in written:
            raise DataError(f"--{option} {given} is {written[os.path.realpath(given)]}, a file "
                            f"this command writes into --out {out}: it would overwrite its "
                            "own input; copy the input elsewhere or choose another --out")


#: slack on :meth:`calib.robot.Robot.reach` for a measured centre: the sag of a compliant
#: arm and a tracker's own error are millimetres, this is 10% + 50 mm
REACH_MARGIN = (1.10, 0.050)


def check_positions(path: str | Path, t: Poses, robot: Robot) -> None:
    """Refuse measured stylus centres (``t.values``: x_mm, y_mm, z_mm, file order) that
    are in another unit: one beyond the robot's reach (plus :data:`REACH_MARGIN`; e.g.
    micrometres), or a set that lies all within 1% of the reach of the base origin,
    inside the robot's base (metres). A DataError naming the file, line, column, value
    and the likely unit."""
    from rig.track import BALL_COLUMNS

    reach_mm = 1e3 * (robot.reach() * REACH_MARGIN[0] + REACH_MARGIN[1])
    norm = np.linalg.norm(t.values, axis=1)

    def cell(k: int) -> str:
        j = int(np.argmax(np.abs(t.values[k])))
        return (f"{path} line {t.lines[k]}, column {BALL_COLUMNS[j]}: "
                f"{t.values[k, j]:.6g} mm")

    far = np.flatnonzero(norm > reach_mm)
    if far.size:
        k = int(far[0])
        hint = ("micrometres instead of mm?" if norm[k] / 1e3 <= reach_mm
                else "positions of another robot, or not in its base frame?")
        raise DataError(f"{cell(k)}: the centre is {norm[k]:.6g} mm from the base origin, "
                        f"beyond the reach of robot {robot.name} ({reach_mm:.0f} mm with "
                        f"margin): {hint}")
    if norm.max() < 0.01 * reach_mm:
        k = int(np.argmax(norm))
        raise DataError(f"{cell(k)}: every centre of the file lies within "
                        f"{norm[k]:.3g} mm of the base origin, inside the base of robot "
                        f"{robot.name} (reach {reach_mm:.0f} mm): metres instead of mm?")


def physical_truth(path: str | Path, samples: Samples, test: Samples, robot: Robot
                   ) -> PhysicalTruth:
    """The measured stylus centres of ``--truth-positions`` (T.csv of ``dialcal track``:
    sample_id, q1_deg..q6_deg, x_mm, y_mm, z_mm) by evaluation set: the rows of the
    held-out touches (``test``; every one must be there, at its joints) and, as the
    workspace, the rows whose id is no touch of ``samples``. A DataError naming the file,
    line and column otherwise, also for centres in another unit than mm
    (:func:`check_positions` against ``robot``'s reach)."""
    from rig.track import BALL_COLUMNS

    t = load_poses(path, values=BALL_COLUMNS, what="truth positions")
    check_positions(path, t, robot)
    row = {str(sid): k for k, sid in enumerate(t.sample_id)}
    missing = [str(s) for s in test.sample_id if str(s) not in row]
    if missing:
        raise DataError(f"{path}: no row for held-out touch(es) {', '.join(missing[:5])}"
                        f"{' ...' if len(missing) > 5 else ''} (track the joints of the "
                        "whole samples CSV: dialcal track --joints samples.csv)")
    # every touch row present must be at its touch's joints (held-out or not: a
    # mismatch anywhere means positions of another session)
    mine = np.array([str(s) in row for s in samples.sample_id], dtype=bool)
    at = np.array([row[str(s)] for s in samples.sample_id[mine]], dtype=int)
    off = np.abs(np.degrees(t.q[at] - samples.q[mine]))
    if off.size and off.max() > 1e-6:
        k, j = np.unravel_index(int(np.argmax(off)), off.shape)
        raise DataError(f"{path} line {t.lines[at[k]]}, column q{j + 1}_deg: touch "
                        f"{samples.sample_id[mine][k]} is at "
                        f"{np.degrees(samples.q[mine][k, j]):.9g} deg in the "
                        "samples, not here: positions of other joints")
    idx = np.array([row[str(s)] for s in test.sample_id], dtype=int)
    ball = t.values / 1e3
    out: PhysicalTruth = {"test_touches": (test.q, ball[idx])} if len(idx) else {}
    touches = {str(s) for s in samples.sample_id}
    ws = np.array([str(s) not in touches for s in t.sample_id], dtype=bool)
    if ws.any():
        out["workspace"] = (t.q[ws], ball[ws])
    return out


def calibrate_refusal(problem: Problem, samples: Samples, path: str | Path,
                      seed: int = 0) -> str | None:
    """Why ``calibrate`` (default options, split seed ``seed``) would refuse these
    samples before fitting, or None: no training touches, or too few for the fit
    (:func:`calib.fit.require_touches` on the training share)."""
    try:
        train, _, _ = _split(samples, seed, path)
        require_enough_touches(problem.with_samples(train), path)
    except DialcalError as err:
        return str(err)
    return None


def require_enough_touches(problem: Problem, path: str | Path) -> None:
    """Refuse, naming the samples file ``path``, a training set too small for the fit
    (:func:`calib.fit.require_touches` on ``problem``'s samples and rank)."""
    from calib.fit import require_touches

    try:
        require_touches(len(problem.samples), len(problem.space.free_names),
                        analyse(problem).rank)
    except DialcalError as err:
        raise type(err)(f"{path}: {err}") from err


def cmd_check(args: argparse.Namespace) -> int:
    """Identifiability and predicted accuracy of a set of touches, before any fit; exit 2
    (after the analysis) when ``calibrate`` would refuse the samples."""
    robot, gauge, samples = _load(args)
    problem = Problem(robot, gauge, samples, prior=_prior(args), noise=args.noise_mm / 1000.0)
    ident = analyse(problem, rtol=args.rtol)
    print_identifiability(ident, warnings_for(problem, ident))
    refusal = calibrate_refusal(problem, samples, args.samples)
    if len(samples) < ident.rank:
        console.print(f"[red]too few touches:[/red] {len(samples)} < {ident.rank} identifiable "
                      "parameters")
        if refusal is None:
            return 1
    else:
        _print_prediction(args, problem, ident, robot, samples)
    if refusal is not None:
        raise DataError(f"calibrate would refuse these samples: {refusal}")
    return 0


def _print_prediction(args: argparse.Namespace, problem: Problem, ident: Identifiability,
                      robot: Robot, samples: Samples) -> None:
    """The predicted 3-D stylus error after calibration, at the touches and the workspace."""
    obj = MapObjective(problem, ident)
    cov, _ = obj.posterior(problem.space.nominal)
    at_touches = obj.predicted_error(cov, samples.q, samples.reading)
    ws = obj.predicted_error(cov, workspace_poses(robot, 300, seed=0))
    console.print(f"[bold]Predicted 3-D stylus error[/bold] after calibration "
                  f"(noise {args.noise_mm:g} mm per touch, prior {args.prior_length_mm:g} mm / "
                  f"{args.prior_angle_deg:g} deg):")
    console.print(f"  at these touch poses: {at_touches['aligned_rms_mm']:.4f} mm RMS aligned "
                  f"({at_touches['raw_rms_mm']:.3f} mm raw)")
    console.print(f"  over the workspace:   {ws['aligned_rms_mm']:.4f} mm RMS aligned "
                  f"({ws['raw_rms_mm']:.3f} mm raw)")


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Fit, evaluate, write report.json and robot_calibrated.yaml."""
    return run_calibrate(args.robot, args.gauge, args.samples, args.out, truth=args.truth,
                         truth_positions=args.truth_positions, method=args.method,
                         noise_mm=args.noise_mm, loss=args.loss,
                         reject_sigma=args.reject_sigma, rtol=args.rtol,
                         prior_length_mm=args.prior_length_mm,
                         prior_angle_deg=args.prior_angle_deg,
                         prior_gain_ppm=args.prior_gain_ppm, seed=args.seed)


def run_calibrate(robot_path: str | Path, gauge_path: str | Path, samples_path: str | Path,
                  out: str | Path, *, truth: str | Path | None = None,
                  truth_positions: str | Path | None = None, method: str = "lm",
                  noise_mm: float | Literal["auto"] = "auto", loss: str = DEFAULT_LOSS,
                  reject_sigma: float = DEFAULT_REJECT_SIGMA, rtol: float = DEFAULT_RTOL,
                  prior_length_mm: float = DEFAULT_PRIOR["length_mm"],
                  prior_angle_deg: float = DEFAULT_PRIOR["angle_deg"],
                  prior_gain_ppm: float = DEFAULT_PRIOR["gain_ppm"],
                  seed: int = 0) -> int:
    """``dialcal calibrate``: screen, fit (``method``, LM), evaluate on the held-out
    touches; writes report.json and, for a usable fit, robot_calibrated.yaml into
    ``out``. ``noise_mm``: mm per touch or "auto"; prior sigmas in mm / deg / ppm.
    Returns 0, or :data:`EXIT_REJECTED` for a fit that is not a usable calibration;
    bad input raises a DataError."""
    if method not in METHODS:
        raise DataError(f"--method {method}: expected one of {', '.join(METHODS)}")
    _refuse_overwriting(out, {"robot": robot_path, "gauge": gauge_path,
                              "samples": samples_path, "truth": truth,
                              "truth-positions": truth_positions}, RESULT_FILES)
    robot, gauge, samples = _load_files(robot_path, gauge_path, samples_path)
    true_robot = load_robot(truth) if truth else None
    train, test, split_text = _split(samples, seed, samples_path)
    console.print(f"held-out touches: {escape(split_text)}", soft_wrap=True)
    noise = noise_mm if noise_mm == "auto" else float(noise_mm) / 1000.0
    problem = Problem(robot, gauge, train, prior=prior_of(prior_length_mm, prior_angle_deg,
                                                          prior_gain_ppm))
    require_enough_touches(problem, samples_path)
    problem, test, screening = _screen(reject_sigma, loss, problem, test)
    train = problem.samples
    test_problem = problem.with_samples(test)
    ident = analyse(problem, rtol=rtol)
    print_identifiability(ident, warnings_for(problem, ident))
    t0 = time.perf_counter()
    with console.status(f"fitting ({method}) ..."):
        fit = fit_lm(problem, ident=ident, noise=noise, loss=loss)
    physical = None if truth_positions is None else physical_truth(truth_positions, samples,
                                                                      test, robot)
    ev = evaluate(problem, test_problem, fit, truth=true_robot,
                  workspace_q=workspace_poses(robot, 500, seed=seed), physical=physical)
    methods = {method: method_entry(problem, fit, ev)}
    report = build_report(problem, ident, methods, inputs_block(
        robot_path, gauge_path, samples_path, len(train), len(test), split_text))
    report["screening"] = screening
    print_summary(method, fit.converged, ev, time.perf_counter() - t0, fit.iterations)
    print_downweighted(methods[method]["loss"])
    return _write(out, problem, fit, report, method)


def print_downweighted(block: dict[str, Any]) -> None:
    """One line on the robust loss and the touches it down-weighted."""
    if block["name"] == "linear":
        return
    low = block["downweighted"]
    shown = ", ".join(f"{e['sample_id']} ({e['residual_mm']:+.3f} mm, w {e['weight']:.2g})"
                      for e in low[:8]) + (f", ... ({len(low) - 8} more)" if len(low) > 8 else "")
    console.print(f"robust loss {block['name']} (scale {block['scale_mm']:.4f} mm): "
                  f"{len(low)} touches down-weighted" + (f": {shown}" if low else ""))


def _write(out: str | Path, problem: Problem, fit: Fit, report: dict[str, Any],
           method: str, quiet: bool = False) -> int:
    """Write the results of an accepted fit; for a rejected one the report only, one line
    on stderr, status 3 (``quiet``: the caller tells, with :func:`_tell`)."""
    why = rejection(problem, fit)
    write_results(out, problem, fit, report, method, rejected=why)
    status = 0 if why is None else EXIT_REJECTED
    if not quiet:
        _tell(status, out, report)
    return status


def _tell(status: int, out: str | Path, report: dict[str, Any]) -> None:
    """What :func:`_write` wrote; a rejection's reason as one line on stderr."""
    rep, yml = Path(out) / "report.json", Path(out) / "robot_calibrated.yaml"
    if status == 0:
        console.print(f"wrote {escape(str(rep))} and {escape(str(yml))}", soft_wrap=True)
        return
    console.print(f"wrote {escape(str(rep))} (no robot_calibrated.yaml: the fit is rejected)",
                  soft_wrap=True)
    print(f"dialcal: rejected: {report['result']['reason']}; wrote {rep} only, no "
          "robot_calibrated.yaml", file=sys.stderr)


@dataclass(frozen=True)
class CompareResult:
    """What :func:`run_compare` did and wrote.

    ``status``: 0, or :data:`EXIT_REJECTED` when the ``method`` fit is not a usable
    calibration (then no robot_calibrated.yaml). ``report``: what report.json holds
    (per method: residuals, true and predicted 3-D error, in mm). ``outcomes``: per
    method, the :class:`calib.compare.Outcome` (fit and evaluation, SI units)."""

    status: int
    method: str
    report: dict[str, Any]
    outcomes: dict[str, Any]
    out: Path

    @property
    def chosen(self) -> dict[str, Any]:
        """The report entry of ``method``, the one asked for."""
        return dict(self.report["methods"][self.method])


def cmd_compare(args: argparse.Namespace) -> int:
    """All seven estimators on one split: tables, report, calibrated robot, .rrd."""
    methods = None if args.methods is None else [m.strip() for m in args.methods.split(",")]
    return run_compare(args.robot, args.gauge, args.samples, args.out, truth=args.truth,
                       truth_positions=args.truth_positions, methods=methods,
                       method=args.method, noise_mm=args.noise_mm,
                       loss=args.loss, reject_sigma=args.reject_sigma, rtol=args.rtol,
                       prior_length_mm=args.prior_length_mm,
                       prior_angle_deg=args.prior_angle_deg,
                       prior_gain_ppm=args.prior_gain_ppm, seed=args.seed).status


def run_compare(robot_path: str | Path, gauge_path: str | Path, samples_path: str | Path,
                out: str | Path, *, truth: str | Path | None = None,
                truth_positions: str | Path | None = None,
                methods: Sequence[str] | None = None, method: str = COMPARE_METHOD,
                noise_mm: float = COMPARE_NOISE_MM, loss: str = DEFAULT_LOSS,
                reject_sigma: float = DEFAULT_REJECT_SIGMA, rtol: float = DEFAULT_RTOL,
                prior_length_mm: float = DEFAULT_PRIOR["length_mm"],
                prior_angle_deg: float = DEFAULT_PRIOR["angle_deg"],
                prior_gain_ppm: float = DEFAULT_PRIOR["gain_ppm"],
                seed: int = 0) -> CompareResult:
    """``dialcal compare``: the estimators (``methods``, default all seven) on one split
    of the samples, screened for gross errors; writes comparison.md, comparison.json,
    calibration.rrd, report.json and, when the ``method`` fit is usable,
    robot_calibrated.yaml into ``out``, and prints the tables. Noise in mm, prior sigmas
    in mm / deg / ppm (as the options). Bad input raises a DataError before any file is
    written; a rejected fit is ``status`` :data:`EXIT_REJECTED`, not an exception."""
    from rich.progress import Progress

    from calib.compare import log_to_rerun, markdown, run_comparison, table_rows
    from calib.estimators import METHODS as ALL
    from calib.rerun_log import RerunObserver, open_recording

    _refuse_overwriting(out, {"robot": robot_path, "gauge": gauge_path,
                              "samples": samples_path, "truth": truth,
                              "truth-positions": truth_positions}, COMPARE_FILES)
    methods = list(ALL) if methods is None else list(methods)
    for m in methods:
        if m not in ALL:
            shown = f"unknown method '{m}'" if m else "an empty method name"
            raise DataError(f"--methods {','.join(methods)!r}: {shown} (known: "
                            f"{', '.join(ALL)}; leave --methods out for all seven)")
    if method not in methods:
        raise DataError(f"--method {method} must be one of the compared methods")
    robot, gauge, samples = _load_files(robot_path, gauge_path, samples_path)
    true_robot = load_robot(truth) if truth else None
    train, test, split_text = _split(samples, seed, samples_path)
    console.print(f"held-out touches: {escape(split_text)}", soft_wrap=True)
    problem = Problem(robot, gauge, train, prior=prior_of(prior_length_mm, prior_angle_deg,
                                                          prior_gain_ppm),
                      noise=noise_mm / 1000.0)
    require_enough_touches(problem, samples_path)
    problem, test, screening = _screen(reject_sigma, loss, problem, test)
    train = problem.samples
    test_problem = problem.with_samples(test)
    ident = analyse(problem, rtol=rtol)
    print_identifiability(ident, warnings_for(problem, ident))
    physical = None if truth_positions is None else physical_truth(truth_positions, samples,
                                                                      test, robot)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # every output goes to a temporary file renamed at the end: an interrupted run
    # leaves the previous complete results (recording, tables, report) untouched
    workspace_q = workspace_poses(robot, 500, seed=seed)
    with replacing(out / "calibration.rrd") as rrd_tmp:
        rec = open_recording(rrd_tmp)
        try:
            with Progress(console=console, transient=True) as bar:
                task = bar.add_task("estimators", total=len(methods))

                def progress(m: str) -> None:
                    bar.update(task, description=f"{m} ({ALL[m].split(' (')[0]})", advance=0)

                outcomes = {}
                for m in methods:
                    progress(m)
                    outcomes.update(run_comparison(
                        problem, test_problem, ident, [m], seed=seed, truth=true_robot,
                        workspace_q=workspace_q, physical=physical,
                        observer=RerunObserver(rec), loss=loss))
                    bar.advance(task)
            log_to_rerun(rec, outcomes, problem, test_problem, method,
                         workspace_q=workspace_q, physical=physical)
            rec.flush()
        finally:
            rec.disconnect()  # closes the file sink (writes the .rrd footer)
        rows = table_rows(outcomes)
        md = markdown(rows)
        entries = {m: method_entry(problem, o.fit, o.evaluation) for m, o in outcomes.items()}
        report = build_report(problem, ident, entries, inputs_block(
            robot_path, gauge_path, samples_path, len(train), len(test), split_text))
        report["screening"] = screening
        with replacing(out / "comparison.md") as md_tmp, \
                replacing(out / "comparison.json") as json_tmp:
            md_tmp.write_text(md)
            json_tmp.write_text(to_json(rows))
            status = _write(out, problem, outcomes[method].fit, report, method, quiet=True)
    console.print(md)
    shown = escape(str(out))
    console.print(f"wrote {shown}/comparison.md, {shown}/comparison.json and "
                  f"{shown}/calibration.rrd (open it with: rerun "
                  f"{escape(shlex.quote(str(Path(out) / 'calibration.rrd')))})", soft_wrap=True)
    failed = [m for m, o in outcomes.items() if not o.fit.converged]
    if failed:
        console.print(f"[yellow]not converged:[/yellow] {', '.join(failed)} (see the table)")
    bounded = [m for m, o in outcomes.items() if o.fit.at_bound]
    if bounded:
        console.print(f"[yellow]at the search-box bound:[/yellow] {', '.join(bounded)} "
                      "(see the table)")
    print_downweighted(entries[method]["loss"])
    _tell(status, out, report)
    return CompareResult(status=status, method=method, report=report, outcomes=outcomes,
                         out=out)


def cmd_devices(args: argparse.Namespace) -> int:
    """Open the rig's devices, print identity, one reading and the joint state, close."""
    from drivers.base import check_timeout
    from rig.config import load_rig
    from rig.devices import rig_devices

    # a NaN deadline is never reached: a silent port would be waited for forever
    timeout = check_timeout(args.timeout, "--timeout")
    rig = load_rig(args.rig)
    console.print(f"[bold]rig[/bold] {escape(rig.name)} ({escape(str(rig.path))})"
                  + (" — emulated devices" if rig.emulate else ""))
    with rig_devices(rig) as dev:
        dev.indicator.open()
        info = dev.indicator.info()
        console.print(f"indicator: {info.backend} {info.model} on {info.port} {info.details}")
        r = dev.indicator.read(timeout=timeout)
        console.print(f"  reading: {r.value * 1e3:.4f} mm (raw frame {r.raw!r})")
        dev.robot.configure()
        rinfo = dev.robot.info()
        console.print(f"robot link: {rinfo.backend} {rinfo.model} on {rinfo.port} "
                      f"{rinfo.details}")
        st = dev.robot.joint_state()
        q = ", ".join(f"{v:.4f}" for v in np.degrees(st.q))
        console.print(f"  joints (deg): [{q}]  flags: {sorted(st.flags) or 'none'}  "
                      f"state: {dev.robot.state.value} (motion refused until activated)")
    console.print("devices closed")
    return 0


def _rrd_chunks(path: Path) -> list[Any]:
    """Every chunk of an .rrd file (Rerun's reader), or a one-line DataError."""
    from rerun.chunk import RrdReader

    if not path.exists():
        raise DataError(f"{path}: no such recording")
    try:
        with warnings.catch_warnings():     # a cut-short file: the error below says it
            warnings.simplefilter("ignore")
            return list(RrdReader(str(path)).stream().to_chunks())
    except Exception as err:  # rerun raises its own error types for a damaged file
        raise DataError(f"{path}: not a readable Rerun recording ({err})") from None


def review_rrd(path: Path) -> tuple[dict[str, int], set[str]]:
    """Rows per entity path and the timelines of an .rrd file."""
    rows: dict[str, int] = {}
    timelines: set[str] = set()
    for c in _rrd_chunks(path):
        rows[str(c.entity_path)] = rows.get(str(c.entity_path), 0) + c.num_rows
        timelines.update(c.timeline_names)
    return rows, timelines


#: the entity a session logs once per touch
TOUCH_ENTITY = "/session/robot/stylus"


def recorded_touches(path: Path) -> list[int]:
    """The program indices of the touches a session recording holds (timeline
    ``touch``), in file order; empty for a recording that is not a session's."""
    out: list[int] = []
    for c in _rrd_chunks(path):
        if str(c.entity_path) == TOUCH_ENTITY and "touch" in c.timeline_names:
            out.extend(int(v) for v in c.to_record_batch().column("touch").to_pylist())
    return out


def cmd_review(args: argparse.Namespace) -> int:
    """What a session's (or a calibration's) .rrd holds, the views of its blueprint (and
    whether each shows something), and how to open it."""
    from calib.rerun_log import read_blueprint

    path = Path(args.rrd)
    rows, timelines = review_rrd(path)
    t = Table(title=f"{path}: {len(rows)} entities, timelines {', '.join(sorted(timelines))}")
    t.add_column("entity path")
    t.add_column("rows", justify="right")
    for k in sorted(rows):
        t.add_row(k, str(rows[k]))
    console.print(t)
    touches = recorded_touches(path)
    if touches:
        missing = sorted(set(range(max(touches) + 1)) - set(touches))
        order = "in program order" if touches == sorted(touches) else "NOT in program order"
        console.print(f"touches recorded: {len(touches)} (program index {min(touches)}.."
                      f"{max(touches)}, {order}; "
                      + (f"missing {missing}" if missing else "none missing") + ")")
    blueprint = read_blueprint(path)
    if blueprint is not None:
        v = Table(title=f"blueprint: {len(blueprint.views)} views (timeline "
                        f"{blueprint.timeline or 'not set'})")
        for col in ("view", "kind", "origin", "contents", "shows"):
            v.add_column(col)
        for view in blueprint.views:
            empty = view.missing(list(rows))
            v.add_row(view.name, view.kind, view.origin, " ".join(view.contents),
                      "NOTHING: " + ", ".join(empty) if empty else "ok")
        console.print(v)
    rerun_bin = Path(sys.executable).with_name("rerun")
    console.print(
        "open it:\n"
        f"  on a desktop:        {rerun_bin} {path}\n"
        f"  in a browser:        {rerun_bin} --serve-web {path}   (then the printed "
        "http://localhost URL; forward the port from a headless machine)"
        + ("\n  no blueprint: the viewer lays the entities out itself" if blueprint is None
           else ""))
    return 0


def print_summary(method: str, converged: bool, ev: Any, seconds: float, iters: int) -> None:
    """Before/after table of residuals and 3-D errors."""
    t = Table(title=f"{method}: {'converged' if converged else 'NOT converged'} "
                    f"in {iters} iterations, {seconds:.2f} s")
    t.add_column("metric")
    t.add_column("before", justify="right")
    t.add_column("after", justify="right")
    for part in ("train", "test"):
        b, a = ev.residuals["before"][part], ev.residuals["after"][part]
        for k in ("rmse_mm", "max_mm"):
            t.add_row(f"{part} residual {k.replace('_mm', '')} (mm)", f"{b[k]:.4f}",
                      f"{a[k]:.4f}")
    for key, pred in ev.predicted.items():
        t.add_row(f"predicted 3-D {key} aligned RMS (mm)", "", f"{pred['aligned_rms_mm']:.4f}")
    for kind, errors in ((str(ev.truth_kind).split(":")[0], ev.true_error),
                         ("geometric", ev.geometric_error)):
        for key, d in (errors or {}).items():
            for k in ("aligned_rms_mm", "raw_rms_mm"):
                t.add_row(f"TRUE 3-D {key} {k.replace('_mm', '').replace('_', ' ')} (mm, "
                          f"{kind})", f"{d['before'][k]:.4f}", f"{d['after'][k]:.4f}")
    console.print(t)


def cmd_synth(args: argparse.Namespace) -> int:
    """Write a synthetic data set with its truth (samples.csv, true_robot.yaml); refuses
    an --out that already holds any of these files (it may be a session's). The test-data
    generator is imported here only, so no other command loads it (tests/test_layers.py)."""
    from calib.synthetic import make_scenario

    out = Path(args.out)
    taken = [name for name in SYNTH_FILES if (out / name).exists()]
    if taken:
        raise DataError(f"--out {out} already holds {', '.join(taken)}: synth never "
                        "overwrites (choose a new --out, or move them aside)")
    robot = load_robot(args.robot)
    gauge = load_gauge(args.gauge)
    sc = make_scenario(robot, gauge, n_train=args.n_train, n_test=args.n_test, seed=args.seed,
                       tilt_max_deg=args.tilt_deg,
                       patch_mm=tuple(args.patch_mm) if args.patch_mm else None,
                       noise=args.noise_mm / 1000.0,
                       repeatability=np.radians(args.repeatability_deg))
    out.mkdir(parents=True, exist_ok=True)
    save_samples(sc.samples, out / "samples.csv")
    save_robot(sc.truth.robot, out / "true_robot.yaml",
               header=f"TRUTH of a synthetic data set (seed {args.seed}); for evaluation only.")
    faces = {fid: {"normal": [round(float(v), 12) for v in n], "offset_mm": round(c * 1e3, 9)}
             for fid, (n, c) in sc.truth.planes.items()}
    (out / "true_faces.yaml").write_text(
        "# TRUE face planes n . x = offset (base frame); for evaluation only\n"
        + yaml.safe_dump(faces, sort_keys=False))
    console.print(f"wrote {len(sc.samples)} touches to {out / 'samples.csv'} "
                  f"(+ true_robot.yaml, true_faces.yaml)")
    return 0


#: Modules that add their own subcommand: each has ``add_parser(sub)`` (sub: the
#: subparsers action), which registers the command and sets ``func``. Keep their
#: top-level imports light (the parser is built for every command).
COMMAND_MODULES: tuple[str, ...] = ("rig.track", "rig.predict", "rig.compensate",
                                   "rig.validate", "rig.export", "rig.frame")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the dialcal command."""
    p = _Parser(prog="dialcal", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"dialcal {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--robot", required=True, help="nominal robot YAML")
        sp.add_argument("--gauge", required=True, help="gauge YAML")
        sp.add_argument("--samples", required=True, help="samples CSV")
        sp.add_argument("--rtol", type=rtol, default=DEFAULT_RTOL,
                        help="relative singular-value tolerance for the rank, "
                        f"{RTOL_RANGE[0]:g}..{RTOL_RANGE[1]:g} (default 1e-6)")
        sp.add_argument("--prior-length-mm", type=prior_length_mm,
                        default=DEFAULT_PRIOR["length_mm"],
                        help="prior sigma of D-H and tool lengths, mm, "
                        f"{PRIOR_LENGTH_RANGE_MM[0]:g}..{PRIOR_LENGTH_RANGE_MM[1]:g} (default 1)")
        sp.add_argument("--prior-angle-deg", type=prior_angle_deg,
                        default=DEFAULT_PRIOR["angle_deg"],
                        help="prior sigma of D-H angles, deg, "
                        f"{PRIOR_ANGLE_RANGE_DEG[0]:g}..{PRIOR_ANGLE_RANGE_DEG[1]:g} "
                        "(default 0.1)")
        sp.add_argument("--prior-gain-ppm", type=prior_gain_ppm,
                        default=DEFAULT_PRIOR["gain_ppm"],
                        help="prior sigma of the indicator span error, ppm, "
                        f"{PRIOR_GAIN_RANGE_PPM[0]:g}..{PRIOR_GAIN_RANGE_PPM[1]:g} "
                        "(default 200)")

    c = sub.add_parser("check", help="identifiability and predicted accuracy, before a fit")
    common(c)
    c.add_argument("--noise-mm", type=noise_mm, default=0.005,
                   help="expected residual noise per touch, mm (default 0.005)")
    c.set_defaults(func=cmd_check)

    def fitting(sp: argparse.ArgumentParser) -> None:
        """What calibrate and compare share beyond the inputs."""
        common(sp)
        sp.add_argument("--out", required=True, type=out_dir, help="output folder")
        sp.add_argument("--truth",
                        help="TRUE robot YAML (synthetic data / twin): the GEOMETRIC true "
                        "3-D error (the true D-H model at the encoder angles)")
        sp.add_argument("--truth-positions", metavar="T.csv",
                        help="measured stylus-ball centres (dialcal track on a twin, or a "
                        "tracker): the PHYSICAL true 3-D error at the held-out touches "
                        "(their sample_id rows) and over the workspace (the other rows)")
        sp.add_argument("--reject-sigma", type=non_negative, default=DEFAULT_REJECT_SIGMA,
                        help="reject touches whose leave-one-out residual exceeds this many "
                        "robust sigmas, one at a time, at most 5%% (0 = keep all; "
                        "default 6)")
        sp.add_argument("--loss", choices=LOSSES, default=DEFAULT_LOSS,
                        help="loss on the touch residuals: linear (least squares) or a "
                        "robust one that down-weights gross errors (scale: "
                        f"{ROBUST_TUNING[DEFAULT_LOSS]:g} x the noise for cauchy, "
                        f"{ROBUST_TUNING['huber']:g} x for huber and soft_l1; the noise "
                        "from the MAD of the residuals with --noise-mm auto). Default "
                        f"{DEFAULT_LOSS}; LM, SCKF and SCKF+LM apply it, SA, PSO, EKF and "
                        "DE stay linear")

    k = sub.add_parser("calibrate", help="fit the robot's D-H errors from touches")
    fitting(k)
    k.add_argument("--method", choices=METHODS, default="lm")
    k.add_argument("--noise-mm", type=_noise, default="auto",
                   help="residual noise for weighting, mm, or 'auto' (default)")
    k.add_argument("--seed", type=seed, default=0, help="seed of the train/test split")
    k.set_defaults(func=cmd_calibrate)

    m = sub.add_parser("compare", help="run the seven estimators of the paper side by side")
    fitting(m)
    m.add_argument("--methods", help="comma-separated subset (default: all seven)")
    m.add_argument("--method", default=COMPARE_METHOD,
                   help=f"whose result becomes robot_calibrated.yaml (default {COMPARE_METHOD})")
    m.add_argument("--noise-mm", type=noise_mm, default=COMPARE_NOISE_MM,
                   help="residual noise all methods weight with, mm (default 0.005)")
    m.add_argument("--seed", type=seed, default=0, help="seed of the split and the methods")
    m.set_defaults(func=cmd_compare)

    d = sub.add_parser("devices", help="open the rig's devices, show identity and one reading")
    d.add_argument("--rig", required=True, help="rig YAML (configs/rigs/)")
    d.add_argument("--timeout", type=positive, default=2.0, help="reading timeout, s")
    d.set_defaults(func=cmd_devices)

    r = sub.add_parser("review", help="list what an .rrd recording holds, and how to open it")
    r.add_argument("rrd", help="session.rrd or calibration.rrd")
    r.set_defaults(func=cmd_review)

    s = sub.add_parser("synth", help="make a synthetic data set with a known truth")
    s.add_argument("--robot", required=True)
    s.add_argument("--gauge", required=True)
    s.add_argument("--out", required=True, type=out_dir)
    s.add_argument("--n-train", type=count, default=160)
    s.add_argument("--n-test", type=seed, default=40)
    s.add_argument("--seed", type=seed, default=1)
    s.add_argument("--tilt-deg", type=tilt, default=40.0)
    s.add_argument("--patch-mm", type=positive, nargs=2, metavar=("U", "V"))
    s.add_argument("--noise-mm", type=non_negative, default=0.001)
    s.add_argument("--repeatability-deg", type=non_negative,
                   default=float(np.degrees(1.5e-6)))
    s.set_defaults(func=cmd_synth)
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dialcal`` console command."""
    from rig.runner import exit_status, stop_signals

    args = build_parser().parse_args(argv)
    try:
        # SIGTERM / SIGHUP unwind like Ctrl-C in every command, so atomic writes remove
        # their temporary files and the exit status says which signal (128 + n)
        with stop_signals():
            return int(args.func(args))
    except DialcalError as err:
        if os.environ.get("DIALCAL_DEBUG"):
            raise
        print(f"dialcal: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        print("dialcal: interrupted", file=sys.stderr)
        return exit_status(err)


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["COMPARE_METHOD", "CompareResult", "main", "run_calibrate", "run_compare"]
