"""Acceptance 1 of issue 6: a simulated session (>= 60 touches, multi-face gauge) ->
gross-error screening -> calibration, on the twin; with the DEFAULT profile (sag, joint
scatter, noise, outliers) and with the joints made rigid (``compliance: false``).

- The true 3-D error at the held-out touch poses, after the best rigid alignment,
  <= 0.1 mm RMS.
- The held-out residual RMSE within 1.5x of the twin's noise floor AT THE HELD-OUT
  TOUCHES: sigma * sqrt(1 + mean h). sigma is the indicator noise, display resolution
  and joint scatter propagated through the joint Jacobian (2.3 um); h is a held-out
  touch's leverage under the training posterior, the variance the fitted parameters
  add there. A designed program has no redundant touches: its held-out touches are
  the informative ones the other 48 do not repeat, and h averages about 2 (measured),
  so even a perfect model shows about 1.8 sigma there (measured 5.1 um default, 4.7 um
  rigid against a 2.4 um sigma: 2.1x and 2.0x sigma, 1.20x and 1.10x the held-out
  floor). The test prints every ratio.

Gravity sag is not a D-H error; the fit absorbs most of it (the true D-H parameters
leave about 0.1 mm at the touches), and the rest shows in the true error: 0.018 mm
default against 0.014 mm rigid.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from rich.console import Console

from calib.fit import fit_lm
from calib.gauge import Gauge, load_gauge
from calib.identifiability import consistent
from calib.objective import MapObjective
from calib.problem import Problem
from calib.robot import Robot, load_robot
from calib.samples import Samples, load_samples
from rig.cli import main as dialcal
from rig.config import load_rig
from rig.runner import plan, run
from rig.store import SessionStore
from sim.twin import TwinProfile, draw_truth, load_profile
from tests.conftest import ROOT, part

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


def _leverage(nominal: Robot, gauge: Gauge, train: Samples, test: Samples, sigma: float
              ) -> np.ndarray:
    """h (N_test,) = j P j^T per test touch, rows per ``sigma`` m, P the training
    posterior (prior included) at the LM fit."""
    prob = Problem(nominal, gauge, train, noise=sigma)
    fit = fit_lm(prob, noise=sigma)
    jw = MapObjective(consistent(prob, fit.x), noise=sigma).weighted_jacobian(fit.x)
    p = np.linalg.inv(np.eye(jw.shape[1]) + jw.T @ jw)
    jt = MapObjective(consistent(prob.with_samples(test), fit.x), noise=sigma).weighted_jacobian(
        fit.x)[:len(test)]
    return np.asarray(np.einsum("ij,jk,ik->i", jt, p, jt))


@pytest.mark.parametrize("compliance", [True, False], ids=["default", "rigid-joints"])
def test_session_then_calibration(tmp_path: Path, compliance: bool) -> None:
    rig_path = _rig(tmp_path, compliance)
    rig = load_rig(rig_path)
    assert rig.twin is not None
    nominal = load_robot(ROOT / rig.twin["robot"])
    gauge = load_gauge(ROOT / rig.twin["gauge"])
    out = tmp_path / "out"
    if compliance:
        # the README's main job itself, shortened: session -> export -> compare (all seven)
        assert main_job(["--rig", str(rig_path), "--touches", "64", "--seed", "3",
                         "--out", str(out)]) == 0
        report = json.loads((out / "report.json").read_text())
        planned = json.loads(SessionStore(out / "session.sqlite").meta()["touches"])
        assert planned >= 60
    else:
        # the same through the runner and 'dialcal calibrate'
        console = Console(file=open(tmp_path / "log.txt", "w"), width=120)
        p = plan(nominal, gauge, touches=64, seed=3, console=console)
        assert not p.refused and len(p.program) >= 60
        res = run(rig, nominal, gauge, p, out, seed=3, console=console, n_test=16)
        assert res.counts.get("ok", 0) >= 60, res.counts
        assert dialcal(["calibrate", "--robot", str(ROOT / rig.twin["robot"]), "--gauge",
                        str(ROOT / rig.twin["gauge"]), "--samples", str(out / "samples.csv"),
                        "--truth", str(res.truth), "--out", str(out / "cal")]) == 0
        report = json.loads((out / "cal" / "report.json").read_text())
    lm = report["methods"]["lm"]
    rmse = lm["residuals"]["after"]["test"]["rmse_mm"]
    aligned = lm["true_error"]["test_touches"]["after"]["aligned_rms_mm"]
    before = lm["true_error"]["test_touches"]["before"]["aligned_rms_mm"]
    samples = load_samples(out / "samples.csv")
    rejected = {e["sample_id"] for e in report["screening"]["rejected_test"]}
    test = samples.subset((samples.split == "test") & ~np.isin(samples.sample_id,
                                                               list(rejected)))
    train = part(samples, "train")
    train = train.subset(~np.isin(train.sample_id, [e["sample_id"] for e in
                                                   report["screening"]["rejected_train"]]))
    floor = _noise_floor(nominal, gauge, load_profile(rig.twin["profile"] if not compliance
                                                       else ROOT / rig.twin["profile"]),
                         int(rig.twin["seed"]), test)
    lev = _leverage(nominal, gauge, train, test, floor / 1e3)
    held_floor = floor * float(np.sqrt(1.0 + np.mean(lev)))
    print(f"e2e ({'default' if compliance else 'rigid joints'}): {len(samples)} good; held-out "
          f"RMSE {rmse * 1e3:.2f} um = {rmse / floor:.2f}x the noise floor "
          f"{floor * 1e3:.2f} um, {rmse / held_floor:.2f}x that at held-out touches "
          f"{held_floor * 1e3:.2f} um (mean leverage {np.mean(lev):.2f}); true aligned "
          f"error {before:.3f} -> {aligned:.4f} mm")
    assert aligned <= 0.1, aligned
    assert aligned < before / 20
    assert rmse <= 1.5 * held_floor, (rmse, floor, held_floor)
