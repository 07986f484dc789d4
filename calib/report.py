"""Evaluate a fit and write the result files: ``report.json`` and ``robot_calibrated.yaml``.

Report layout (version 1)::

    {"format": "dialcal-report", "version": 1, "software": ..., "created": ...,
     "inputs": {robot, gauge, samples: {path, sha256}, n_train, n_test, split},
     "identifiability": {...},  "warnings": [...],  "notes": [...],
     "methods": {"lm": {"converged", "at_bound", "message", "iterations", "nfev", "wall_time_s",
                        "noise_assumed_mm", "noise_estimated_mm", "noise_settled", "cost_history",
                        "rms_history_mm", "parameters": {name: {...}},
                        "residuals": {"before": {train, test}, "after": {train, test}},
                        "predicted_error": {...}, "true_error": {...},
                        "true_error_against": "physical: ..." | "geometric: ...",
                        "geometric_error": {...},
                        "loss": {"name", "scale_mm", "scale_sigmas",
                                 "downweighted": [{sample_id, residual_mm, weight}]}}},
     "result": {"method", "accepted", "reason"}}

``true_error``: per evaluation set (``test_touches``, ``workspace``) the 3-D stylus
error before and after, raw and aligned, against what ``true_error_against`` names: the
PHYSICAL stylus (measured centres, e.g. the twin's tracker, ``--truth-positions``) or
the truth's GEOMETRIC model (``--truth`` alone, synthetic data); with both,
``geometric_error`` holds the geometric figures beside the physical ones.

``loss``: the loss on the touch residuals (``linear``: least squares, scale null), its
scale (mm and in noise sigmas) and the training touches it down-weighted below
:data:`calib.fit.DOWNWEIGHT_REPORT`, lowest weight first. ``result``: whether the
chosen method's fit became ``robot_calibrated.yaml`` (``accepted``) or why not
(:func:`calib.fit.rejection`).

All lengths in mm, angles in degrees, with the unit in the key. The JSON is strict
(RFC 8259): a number that is not finite (NaN padding of a cost history, an infinite
condition number) is written as ``null``.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calib import __version__
from calib.fit import DOWNWEIGHT_REPORT, ROBUST_TUNING, Fit
from calib.identifiability import Identifiability, warnings_for
from calib.io import json_safe, sha256_file
from calib.kinematics import FloatArray
from calib.metrics import physical_error, position_error, residual_metrics
from calib.objective import MapObjective
from calib.problem import Problem
from calib.robot import Robot, save_robot

METRIC_NOTE = (
    "Residual metrics: RMSE = sqrt(mean r^2), MAE = mean |r|, STD = standard deviation of r, "
    "MAX = max |r| (the paper's eqs. 30-31 are mis-typed). 'train' touches were fitted, "
    "'test' touches were held out."
)
ALIGN_NOTE = (
    "A co-estimated fixture cannot pin the base frame (theta1 and d1 trade against the "
    "fixture's pose): 3-D errors are given raw and after the best rigid alignment; the "
    "aligned figure is what the calibration can deliver."
)


@dataclass(frozen=True)
class Evaluation:
    """Metrics of one fit (see :func:`evaluate`)."""

    residuals: dict[str, dict[str, dict[str, float]]]
    predicted: dict[str, dict[str, float]]
    true_error: dict[str, dict[str, dict[str, float]]] | None
    #: what ``true_error`` was measured against: :data:`PHYSICAL` or :data:`GEOMETRIC`
    truth_kind: str | None = None
    #: the GEOMETRIC error beside a physical ``true_error`` (both truths given)
    geometric_error: dict[str, dict[str, dict[str, float]]] | None = None


#: what a true 3-D error was measured against
PHYSICAL = "physical: measured stylus-ball centres (tracker), plunger free"
GEOMETRIC = "geometric: the true D-H model at the encoder angles"

#: measured stylus-ball centres by evaluation set ('test_touches', 'workspace'):
#: (joint angles (M, 6) rad, centres (M, 3) m)
PhysicalTruth = dict[str, tuple[FloatArray, FloatArray]]


def evaluate(train: Problem, test: Problem, fit: Fit, truth: Robot | None = None,
             workspace_q: FloatArray | None = None,
             physical: PhysicalTruth | None = None) -> Evaluation:
    """Residuals before/after on train and test, predicted and (with a truth) true 3-D
    error.

    3-D errors are evaluated at the held-out touch poses (predicted and geometric: with
    their readings) and, if ``workspace_q`` (M, 6) rad is given, at those workspace
    poses (reading 0). With ``physical`` (measured centres of the held-out touch poses
    and of the workspace poses, whose joints are then the workspace) the true error is
    PHYSICAL, at reading 0, and the geometric one (with ``truth``) is given beside it.
    """
    x0 = train.space.nominal
    residuals = {
        "before": {"train": residual_metrics(train.residuals(x0)),
                   "test": residual_metrics(test.residuals(x0))},
        "after": {"train": residual_metrics(train.residuals(fit.x)),
                  "test": residual_metrics(test.residuals(fit.x))},
    }
    predicted: dict[str, dict[str, float]] = {}
    sets: dict[str, tuple[FloatArray, FloatArray | None]] = {}
    if len(test.samples):
        sets["test_touches"] = (test.samples.q, test.samples.reading)
    if physical is not None and "workspace" in physical:
        workspace_q = physical["workspace"][0]
    if workspace_q is not None:
        sets["workspace"] = (workspace_q, None)
    if fit.cov is not None:
        obj = MapObjective(train)
        for key, (q, rd) in sets.items():
            predicted[key] = obj.predicted_error(fit.cov, q, rd, x=fit.x)
    calibrated = train.robot_at(fit.x)
    geometric = None
    if truth is not None:
        geometric = {
            key: {"before": position_error(train.robot, truth, q, rd),
                  "after": position_error(calibrated, truth, q, rd)}
            for key, (q, rd) in sets.items()
        }
    if physical is not None:
        true_error = {key: {"before": physical_error(train.robot, q, ball),
                            "after": physical_error(calibrated, q, ball)}
                      for key, (q, ball) in physical.items()}
        return Evaluation(residuals, predicted, true_error, PHYSICAL, geometric)
    return Evaluation(residuals, predicted, geometric,
                      GEOMETRIC if geometric is not None else None)


def parameter_table(problem: Problem, fit: Fit) -> dict[str, dict[str, Any]]:
    """Per parameter: nominal, estimate, change and posterior sigma in display units."""
    sp = problem.space
    out: dict[str, dict[str, Any]] = {}
    sd = np.sqrt(np.clip(np.diag(fit.cov), 0, None)) if fit.cov is not None else None
    for i, name in enumerate(sp.names):
        nom, unit = sp.display(i, float(sp.nominal[i]))
        est, _ = sp.display(i, float(fit.x[i]))
        row: dict[str, Any] = {
            f"nominal_{unit}": nom,
            f"estimate_{unit}": est,
            f"change_{unit}": est - nom,
            "estimated": bool(sp.free[i]),
        }
        if sd is not None and sp.free[i]:
            row[f"sigma_prior_{unit}"] = sp.display(i, float(sp.sigma[i]))[0]
            row[f"sigma_posterior_{unit}"] = sp.display(i, float(sd[i]))[0]
        out[name] = row
    return out


def method_entry(problem: Problem, fit: Fit, ev: Evaluation) -> dict[str, Any]:
    """The report block of one method."""
    entry: dict[str, Any] = {
        "converged": fit.converged,
        "at_bound": fit.at_bound,
        "message": fit.message,
        "iterations": fit.iterations,
        "nfev": fit.nfev,
        "wall_time_s": fit.wall_time_s,
        "noise_assumed_mm": fit.noise_m * 1e3,
        "noise_estimated_mm": fit.noise_estimated_m * 1e3,
        "noise_settled": fit.noise_settled,
        "cost_history": fit.cost_history,
        "rms_history_mm": fit.rms_history_mm,
        "residuals": ev.residuals,
        "predicted_error": ev.predicted,
        "parameters": parameter_table(problem, fit),
    }
    if ev.true_error is not None:
        entry["true_error"] = ev.true_error
        entry["true_error_against"] = ev.truth_kind
    if ev.geometric_error is not None:
        entry["geometric_error"] = ev.geometric_error
    entry["loss"] = loss_block(problem, fit)
    entry.update({k: v for k, v in fit.extra.items() if k != "x_history"})
    return entry


def loss_block(problem: Problem, fit: Fit) -> dict[str, Any]:
    """The loss a fit used, its scale, and the touches it down-weighted (weight below
    :data:`calib.fit.DOWNWEIGHT_REPORT`), worst first, with residual and weight."""
    robust = fit.loss != "linear"
    block: dict[str, Any] = {
        "name": fit.loss,
        "scale_mm": fit.loss_scale_m * 1e3 if robust else None,
        "scale_sigmas": ROBUST_TUNING[fit.loss] if robust else None,
        "downweighted": [],
    }
    if robust and fit.weights is not None:
        r = problem.residuals(fit.x)
        low = np.flatnonzero(fit.weights < DOWNWEIGHT_REPORT)
        block["downweighted"] = [
            {"sample_id": str(problem.samples.sample_id[k]), "residual_mm": float(r[k] * 1e3),
             "weight": float(fit.weights[k])}
            for k in low[np.argsort(fit.weights[low], kind="stable")]]
    return block


def build_report(problem: Problem, ident: Identifiability, methods: dict[str, dict[str, Any]],
                 inputs: dict[str, Any]) -> dict[str, Any]:
    """The whole report mapping."""
    notes = [METRIC_NOTE, ALIGN_NOTE,
             "Predicted errors propagate the posterior covariance (data + prior) of the "
             "parameters to the stylus; unidentifiable directions keep their prior."]
    return {
        "format": "dialcal-report",
        "version": 1,
        "software": f"dialcal {__version__}",
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "inputs": inputs,
        "identifiability": ident.to_dict(),
        "warnings": warnings_for(problem, ident),
        "notes": notes,
        "methods": methods,
    }


def inputs_block(robot_path: str | Path, gauge_path: str | Path, samples_path: str | Path,
                 n_train: int, n_test: int, split: str) -> dict[str, Any]:
    """Where the data came from, with hashes, for the report and the calibrated YAML."""
    return {
        "robot": {"path": str(robot_path), "sha256": sha256_file(robot_path)},
        "gauge": {"path": str(gauge_path), "sha256": sha256_file(gauge_path)},
        "samples": {"path": str(samples_path), "sha256": sha256_file(samples_path)},
        "n_train": n_train,
        "n_test": n_test,
        "split": split,
    }


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same folder, so the rename is atomic) to write
    into; renamed onto ``path`` when the block ends normally, removed when it raises
    (a KeyboardInterrupt too). An interrupted run so leaves the previous ``path``
    whole, never a truncated one. The temporary is ``.NAME.PID.part`` with NAME cut
    short (:func:`_temporary_name`), so that any legal name has a legal temporary."""
    path = Path(path)
    tmp = path.with_name(_temporary_name(path.name))
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:       # a signal between the write and the rename included
        tmp.unlink(missing_ok=True)
        raise


#: the most bytes of a file's name its temporary's name repeats (a name holds 255)
TEMPORARY_STEM_BYTES = 100


def _temporary_name(name: str) -> str:
    """``.NAME.PID.part``, at most 123 bytes: a NAME longer than
    :data:`TEMPORARY_STEM_BYTES` is cut to them and ``~`` and 8 hex digits of its hash
    added (two long names alike in their first bytes keep apart temporaries). Not
    :mod:`tempfile`: it makes its files 0600, and the renamed file would keep that."""
    raw = os.fsencode(name)
    if len(raw) > TEMPORARY_STEM_BYTES:
        name = f"{os.fsdecode(raw[:TEMPORARY_STEM_BYTES])}~{hashlib.sha256(raw).hexdigest()[:8]}"
    return f".{name}.{os.getpid()}.part"


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (see :func:`replacing`)."""
    with replacing(path) as tmp:
        tmp.write_text(text)


def write_results(out: str | Path, problem: Problem, fit: Fit, report: dict[str, Any],
                  method: str, *, rejected: str | None = None) -> tuple[Path, Path | None]:
    """Write ``report.json`` and ``robot_calibrated.yaml`` into ``out``; return both paths.

    A ``rejected`` fit (the reason: see :func:`calib.fit.rejection`) writes the report
    only, with ``"result": {"accepted": false, "reason": ...}``: no robot YAML (a fit
    with a tool length <= 0 could not even be loaded back), and a robot_calibrated.yaml
    of an earlier run in ``out`` is renamed ``robot_calibrated.yaml.stale`` so that it
    cannot be mistaken for this run's result. The YAML path is then None.

    Each file is written to a temporary file beside it and renamed (:func:`replacing`):
    an interrupted run leaves the previous results whole."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rep_path = out / "report.json"
    report["result"] = {"method": method, "accepted": rejected is None, "reason": rejected}
    yaml_path = out / "robot_calibrated.yaml"
    if rejected is not None:
        write_text(rep_path, to_json(report))
        if yaml_path.exists():
            yaml_path.replace(out / "robot_calibrated.yaml.stale")
        return rep_path, None
    entry = report["methods"][method]
    test = entry["residuals"]["after"]["test"]
    calibration = {
        "method": method,
        "date": report["created"],
        "software": report["software"],
        "samples_sha256": report["inputs"]["samples"]["sha256"],
        "nominal_robot_sha256": report["inputs"]["robot"]["sha256"],
        "gauge": report["inputs"]["gauge"]["path"],
        "converged": fit.converged,
        "identifiable_set": list(fit.ident.base_parameters),
        "unidentifiable_combinations": list(fit.ident.combinations),
        "metrics": {
            "train_rmse_mm": entry["residuals"]["after"]["train"]["rmse_mm"],
            "test_rmse_mm": test["rmse_mm"],
            "test_max_mm": test["max_mm"],
            "predicted_aligned_rms_mm": entry["predicted_error"].get("test_touches", {}).get(
                "aligned_rms_mm"),
        },
    }
    robot = problem.robot_at(fit.x, fit.cov)
    with replacing(rep_path) as rep_tmp, replacing(yaml_path) as yaml_tmp:
        rep_tmp.write_text(to_json(report))
        save_robot(robot, yaml_tmp, calibration=calibration,
                   header=f"Calibrated by dialcal ({method}); feed back as a nominal model.\n"
                          "Same schema as the input robot, plus the calibration: block.")
    return rep_path, yaml_path


RESULT_FILES = ("report.json", "robot_calibrated.yaml", "robot_calibrated.yaml.stale")
"""The files :func:`write_results` writes (or renames) in its output folder."""


def to_json(obj: Any) -> str:
    """Strict JSON text of ``obj`` (indented, newline-terminated), converted by
    :func:`calib.io.json_safe`: numpy values as numbers, dates as ISO text, NaN and
    infinities as null, any other object as its text."""
    return json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n"
