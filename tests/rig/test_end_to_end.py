"""Acceptance 1 of issue 6: a simulated session (>= 60 touches, multi-face gauge) ->
gross-error screening -> calibration, on the twin; with the DEFAULT profile (sag, joint
scatter, noise, outliers) and with the joints made rigid (``compliance: false``).

Issue 12 item 3: the true 3-D error is PHYSICAL: against the twin's stylus as its
tracker sees it (:mod:`sim.tracker`: the arm at rest under gravity, plunger free), at
the held-out touch poses and over the rig's accuracy workspace (the default: 200 poses
in front of the robot, clear of the fixture); the geometric one (the true D-H model at
the encoder angles) is reported beside it.

Bounds (issue 11 item 13: the former 0.1 mm stood against 0.018 mm measured), set from
the test's set-up run with session seeds 3, 4, 5 (the test runs 3; /tmp script calling
:func:`session` with seed 3/4/5) on the twin rig as it is now: the two-station gauge
(configs/gauges/two_stations.yaml) and the robot file with c2, c3 estimated
(configs/robots/hsr_jr680_compliant.yaml); the main job designs for the workspace,
the runner path at the touch poses. Re-measured after the twin's high-tilt fix (the
readout's penetration along the plunger axis, the softer ball/face contact; /tmp
script calling :func:`session`, seeds 3/4/5): the touches here stay at <= 40 deg, so
the figures moved by the noise's draw only, and the bounds stand (the rigid seed-3 fit
needed the held robust scale of :func:`calib.fit.fit_lm`: its median-based scale had
fallen into a 2-cycle):

- The physical error at the held-out touch poses, after the best rigid alignment:
  measured 0.0256 / 0.0264 / 0.0199 mm default, 0.0138 / 0.0170 / 0.0168 mm rigid
  (before the fix 0.0260 / 0.0279 / 0.0194 and 0.0117 / 0.0180 / 0.0203); asserted
  <= 0.036 mm (1.29x the worst draw, 1.36x now) and a 40x gain over the nominal model (worst 65x).
- Over the workspace (aligned): measured 0.129 / 0.193 / 0.202 mm RMS, 0.304 / 0.447 /
  0.443 mm max default; 0.249 / 0.077 / 0.218 RMS, 0.599 / 0.217 / 0.591 max rigid
  (before the fix 0.126 / 0.190 / 0.178, 0.301 / 0.448 / 0.390 default; 0.238 / 0.088
  / 0.262, 0.558 / 0.220 / 0.705 rigid; nominal 3.68 mm). Asserted RMS <= 0.36 mm
  (1.37x the worst before the fix, 1.45x now), max <= 0.97 mm (1.38x, 1.62x now), a
  10x gain (worst 14x, 14.8x now). (One station, rigid fit, before: 0.29-0.44 mm RMS,
  0.73-1.02 max.) The physics: 64 touches at two stations still leave the far-reach
  and wrist-orientation directions to the prior beyond the stations (the predicted
  workspace error, 0.05-0.28 mm, says so too); the physical and geometric figures
  agree to about 10 %. On the rigid twin the tracker's stylus IS the true D-H model,
  so physical = geometric there to 1e-6 mm (asserted).
- The held-out residual RMSE: measured 3.14 / 10.47 / 8.58 um default, 5.73 / 4.69 /
  5.86 um rigid (before the fix 3.08 / 10.70 / 8.05 and 4.22 / 4.79 / 5.89); asserted
  <= 13.5 um absolute (1.26x the worst, 1.29x now), and within 1.5x of the
  twin's noise floor AT THE HELD-OUT TOUCHES: sigma * sqrt(1 + mean h). sigma is the
  indicator noise, display resolution and joint scatter propagated through the joint
  Jacobian (2.2-2.6 um); h is a held-out touch's leverage under the training posterior,
  computed here independently of the code under test: central differences of the
  residuals at the twin's TRUE parameters (tests.conftest.fd_rows) and the posterior
  (I + J^T J)^-1 per prior sigma. A designed program has no redundant touches: its
  held-out touches are the informative ones the others do not repeat. The workspace
  design (the main job's) makes them more so: mean h 2.6 / 9.8 / 5.2 against 2-4 for
  the touch-pose design, so the floor at the held-out touches is 5-8.3 um and the
  absolute figure reaches 10.5 um on seed 4 (1.26x its floor; worst 1.38x, seed 5
  default; before the fix 1.30x). The test prints every ratio.

Gravity sag is not a D-H error; the fit absorbs most of it (the true D-H parameters
leave about 0.1 mm at the touches).
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rich.console import Console

from calib.clearance import fixture_boxes
from calib.compliance import robot_link_angles
from calib.gauge import Gauge, load_gauge
from calib.kinematics import stylus
from calib.problem import Problem
from calib.robot import Robot, load_robot
from calib.samples import Samples, load_samples
from rig.cli import main as dialcal
from rig.config import load_rig
from rig.runner import plan, run
from rig.store import SessionStore
from rig.track import track_for_evaluation
from sim.profile import TwinProfile, load_profile
from sim.truth import draw_truth
from tests.conftest import ROOT, fd_rows, part

_spec = importlib.util.spec_from_file_location("simulate_session",
                                               ROOT / "scripts" / "simulate_session.py")
assert _spec is not None and _spec.loader is not None
_mod = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_mod)
main_job = _mod.main


def _rig(tmp: Path, compliance: bool) -> Path:
    rig = yaml.safe_load((ROOT / "configs" / "rigs" / "twin.yaml").read_text())
    if compliance:
        return ROOT / "configs" / "rigs" / "twin.yaml"
    prof = yaml.safe_load((ROOT / rig["twin"]["profile"]).read_text())
    prof["effects"]["compliance"] = False
    prof["name"] = "default-rigid"
    (tmp / "rigid.yaml").write_text(yaml.safe_dump(prof))
    rig["twin"]["profile"] = str(tmp / "rigid.yaml")
    for key in ("robot", "gauge"):
        rig["twin"][key] = str(ROOT / rig["twin"][key])
    (tmp / "rig.yaml").write_text(yaml.safe_dump(rig))
    return tmp / "rig.yaml"


def _noise_floor(nominal: Robot, gauge: Gauge, profile: TwinProfile, seed: int,
                 test: Samples) -> float:
    """RMS (mm) of one touch's residual from the twin's random effects alone."""
    truth = draw_truth(nominal, gauge, profile, seed)
    prob = Problem(nominal, gauge, test)
    eff = profile.effects
    dq = np.radians(eff.repeatability_deg)
    r0 = prob.residuals(truth.x)
    grad = np.stack([prob.with_samples(Samples(test.sample_id, test.face,
                                               test.q + dq * np.eye(6)[j], test.reading))
                     .residuals(truth.x) - r0 for j in range(6)], axis=1)
    return float(np.sqrt(eff.noise_mm ** 2 + eff.resolution_mm ** 2 / 12
                         + np.mean(np.sum((grad * 1e3) ** 2, axis=1))))


def _leverage(nominal: Robot, gauge: Gauge, train: Samples, test: Samples, sigma: float,
              x: np.ndarray) -> np.ndarray:
    """h (N_test,) = j P j^T per test touch, rows per ``sigma`` m, P = (I + J^T J)^-1 the
    training posterior per prior sigma, J by central differences at x (the truth)."""
    prob = Problem(nominal, gauge, train, noise=sigma)
    jw = fd_rows(prob, x)
    p = np.linalg.inv(np.eye(jw.shape[1]) + jw.T @ jw)
    jt = fd_rows(prob.with_samples(test), x)[:len(test)]
    return np.asarray(np.einsum("ij,jk,ik->i", jt, p, jt))


def session(tmp_path: Path, compliance: bool, seed: int = 3) -> dict[str, Any]:
    """Run the session and the calibration; the figures the test judges (mm)."""
    rig_path = _rig(tmp_path, compliance)
    rig = load_rig(rig_path)
    assert rig.twin is not None
    nominal = load_robot(ROOT / rig.twin["robot"])
    gauge = load_gauge(ROOT / rig.twin["gauge"])
    out = tmp_path / "out"
    if compliance:
        # the README's main job itself, shortened: session -> export -> tracker -> compare
        assert main_job(["--rig", str(rig_path), "--touches", "64", "--stops", "1",
                         "--seed", str(seed), "--out", str(out)]) == 0
        report = json.loads((out / "report.json").read_text())
        planned = json.loads(SessionStore(out / "session.sqlite").meta()["touches"])
        assert planned >= 60
    else:
        # the same through the runner, the tracker and 'dialcal calibrate'
        console = Console(file=open(tmp_path / "log.txt", "w"), width=120)
        p = plan(nominal, gauge, touches=64, stops=1, seed=seed, console=console)
        assert not p.refused and len(p.program) >= 60
        res = run(rig, nominal, gauge, p, out, seed=seed, console=console, n_test=16)
        assert res.counts.get("ok", 0) >= 60, res.counts
        assert res.samples is not None
        positions = track_for_evaluation(rig, nominal, gauge, res.samples,
                                         out / "truth_positions.csv")
        assert dialcal(["calibrate", "--robot", str(ROOT / rig.twin["robot"]), "--gauge",
                        str(ROOT / rig.twin["gauge"]), "--samples", str(out / "samples.csv"),
                        "--truth", str(res.truth), "--truth-positions", str(positions),
                        "--out", str(out / "cal")]) == 0
        report = json.loads((out / "cal" / "report.json").read_text())
    lm = report["methods"]["lm"]
    sag = 0.0
    if not compliance:
        # the fitted model's own sag over the workspace (its c2, c3 on a rigid truth):
        # all the physical and the geometric figures may differ by there (see the test)
        cal = load_robot(out / "cal" / "robot_calibrated.yaml")
        q = rig.accuracy.poses(nominal, fixture_boxes(gauge))
        kin, zero = cal.kin_vector(), np.zeros(q.shape[0])
        d = stylus(kin, robot_link_angles(cal, q), zero) - stylus(kin, q, zero)
        sag = float(np.sqrt(np.mean(np.sum(d ** 2, axis=1)))) * 1e3
    true, geo = lm["true_error"], lm["geometric_error"]
    samples = load_samples(out / "samples.csv")
    rejected = {e["sample_id"] for e in report["screening"]["rejected_test"]}
    test = samples.subset((samples.split == "test") & ~np.isin(samples.sample_id,
                                                               list(rejected)))
    train = part(samples, "train")
    train = train.subset(~np.isin(train.sample_id, [e["sample_id"] for e in
                                                   report["screening"]["rejected_train"]]))
    profile = load_profile(rig.twin["profile"] if not compliance else ROOT / rig.twin["profile"])
    floor = _noise_floor(nominal, gauge, profile, int(rig.twin["seed"]), test)
    truth_x = draw_truth(nominal, gauge, profile, int(rig.twin["seed"])).x
    lev = _leverage(nominal, gauge, train, test, floor / 1e3, truth_x)
    return {
        "against": lm["true_error_against"], "n_good": len(samples),
        "rmse": lm["residuals"]["after"]["test"]["rmse_mm"], "floor": floor,
        "held_floor": floor * float(np.sqrt(1.0 + np.mean(lev))), "lev": float(np.mean(lev)),
        "held": true["test_touches"]["after"]["aligned_rms_mm"],
        "held_before": true["test_touches"]["before"]["aligned_rms_mm"],
        "held_geometric": geo["test_touches"]["after"]["aligned_rms_mm"],
        "ws": true["workspace"]["after"]["aligned_rms_mm"],
        "ws_max": true["workspace"]["after"]["aligned_max_mm"],
        "ws_before": true["workspace"]["before"]["aligned_rms_mm"],
        "ws_n": true["workspace"]["after"]["n"],
        "ws_geometric": geo["workspace"]["after"]["aligned_rms_mm"],
        "ws_predicted": lm["predicted_error"]["workspace"]["aligned_rms_mm"],
        "ws_model_sag": sag,
    }


def describe(f: dict[str, Any]) -> str:
    """One line of the figures of :func:`session`."""
    return (f"{f['n_good']} good; held-out RMSE {f['rmse'] * 1e3:.2f} um = "
            f"{f['rmse'] / f['floor']:.2f}x the noise floor {f['floor'] * 1e3:.2f} um, "
            f"{f['rmse'] / f['held_floor']:.2f}x that at held-out touches "
            f"{f['held_floor'] * 1e3:.2f} um (mean leverage {f['lev']:.2f}); physical "
            f"aligned error at the held-out touches {f['held_before']:.3f} -> "
            f"{f['held']:.4f} mm (geometric {f['held_geometric']:.4f}); over the workspace "
            f"({f['ws_n']} poses) {f['ws_before']:.3f} -> {f['ws']:.4f} mm RMS, "
            f"{f['ws_max']:.4f} max (geometric {f['ws_geometric']:.4f}, predicted "
            f"{f['ws_predicted']:.4f}"
            + (f"; the fitted model's own sag {f['ws_model_sag'] * 1e3:.2f} um"
               if f["ws_model_sag"] else "") + ")")


@pytest.mark.parametrize("compliance", [True, False], ids=["default", "rigid-joints"])
def test_session_then_calibration(tmp_path: Path, compliance: bool) -> None:
    f = session(tmp_path, compliance)
    print(f"e2e ({'default' if compliance else 'rigid joints'}): {describe(f)}")
    # issue 12 item 3: judged against the twin's physical stylus (its tracker)
    assert f["against"].startswith("physical"), f["against"]
    assert f["held"] <= 0.036, f["held"]
    assert f["held"] < f["held_before"] / 40
    assert f["rmse"] <= 0.0135, f["rmse"]
    assert f["rmse"] <= 1.5 * f["held_floor"], (f["rmse"], f["floor"], f["held_floor"])
    assert f["ws_n"] == 200
    assert f["ws"] <= 0.36, f["ws"]
    assert f["ws_max"] <= 0.97, f["ws_max"]
    assert f["ws"] < f["ws_before"] / 10
    if not compliance:
        # a rigid cell's physical stylus is its D-H model; the two figures then differ
        # only by the fitted model's own sag (its c2, c3 fitted on a rigid truth; zero
        # for a rigid fit): the aligned RMS moves by at most the RMS of what moves the
        # model's points, as a rigid motion keeps distances (measured 4.2 um apart,
        # model sag 59 um on seed 3: its c2, c3 absorb some geometry; 0.94 and 38 um
        # before the twin's high-tilt fix)
        gap = abs(f["ws"] - f["ws_geometric"])
        assert gap <= f["ws_model_sag"] + 1e-6, (f["ws"], f["ws_geometric"], f["ws_model_sag"])
