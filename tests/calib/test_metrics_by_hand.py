"""Accuracy metrics against hand computation and against independent routes (the
mutation run of benchmarks/mutation.py found these contracts untested)."""

from __future__ import annotations

import numpy as np
import pytest

from calib import metrics as m
from calib.kinematics import I_TOOL, N_KIN, kin_index, stylus, stylus_jacobian
from calib.objective import MapObjective
from calib.problem import Problem
from calib.robot import Robot
from calib.samples import Samples
from tests.conftest import gauge

EMPTY = Samples(np.array([], dtype=str), np.array([], dtype=str), np.zeros((0, 6)), np.zeros(0))


def _predicted(robot: Robot, cov_kin: np.ndarray, q: np.ndarray,
               reading: np.ndarray | None = None) -> dict[str, float]:
    """MapObjective.predicted_error of a covariance on the kinematic block only."""
    prob = Problem(robot, gauge("plate_block_angles"), EMPTY, noise=1e-6)
    cov = np.zeros((prob.n_params, prob.n_params))
    cov[:N_KIN, :N_KIN] = cov_kin
    return MapObjective(prob).predicted_error(cov, q, reading)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' formula, written out (not the code under test)."""
    x, y, z = axis / np.linalg.norm(axis)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def _poses(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.2, 1.2, (n, 6))


def test_residual_metrics_by_hand() -> None:
    """r = (1, -2, 3, -4) um: RMSE sqrt(7.5), MAE 2.5, STD sqrt(7.25) (mean -0.5), MAX 4."""
    r = np.array([1.0, -2.0, 3.0, -4.0]) * 1e-6
    got = m.residual_metrics(r)
    assert got["n"] == 4
    assert got["rmse_mm"] == pytest.approx(np.sqrt(7.5) * 1e-3, rel=1e-12)
    assert got["mae_mm"] == pytest.approx(2.5e-3, rel=1e-12)
    assert got["std_mm"] == pytest.approx(np.sqrt(7.25) * 1e-3, rel=1e-12)
    assert got["max_mm"] == pytest.approx(4e-3, rel=1e-12)


def test_residual_metrics_of_no_residuals_are_nan() -> None:
    got = m.residual_metrics(np.array([]))
    assert got["n"] == 0
    assert all(np.isnan(got[key]) for key in ("rmse_mm", "mae_mm", "std_mm", "max_mm"))


@pytest.mark.parametrize("mirror", [False, True])
def test_kabsch_recovers_a_known_rigid_motion(mirror: bool) -> None:
    """b = R a + t exactly: R and t come back. With the SVD's best orthogonal fit a
    reflection (b is a mirror image of a), the answer is still a proper rotation."""
    rng = np.random.default_rng(11)
    a = rng.normal(0, 0.3, (12, 3))
    rot = _rotation(np.array([0.3, -1.0, 0.5]), 0.7)
    t = np.array([0.1, -0.2, 0.3])
    b = a @ rot.T + t
    if mirror:
        b = b * np.array([1.0, 1.0, -1.0])
    got_rot, got_t = m.kabsch(a, b)
    assert np.linalg.det(got_rot) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(got_rot @ got_rot.T, np.eye(3), atol=1e-12)
    if not mirror:
        np.testing.assert_allclose(got_rot, rot, atol=1e-12)
        np.testing.assert_allclose(got_t, t, atol=1e-12)


def test_position_error_raw_and_aligned(jr680: Robot) -> None:
    """A base-z offset of the model is a rigid shift: raw error is its size at every pose,
    the aligned error is zero. A tool-length error is not rigid over varied poses."""
    q = _poses(20, 12)
    kin = jr680.kin_vector().copy()
    kin[kin_index("d", 1)] += 0.4e-3
    shifted = m.position_error(jr680.with_kin_vector(kin), jr680, q)
    assert shifted["n"] == 20
    assert shifted["raw_rms_mm"] == pytest.approx(0.4, rel=1e-9)
    assert shifted["raw_max_mm"] == pytest.approx(0.4, rel=1e-9)
    assert shifted["aligned_rms_mm"] < 1e-9
    assert shifted["aligned_max_mm"] < 1e-9

    kin = jr680.kin_vector().copy()
    kin[I_TOOL + 2] += 0.3e-3
    reading = np.full(20, 0.005)
    longer = m.position_error(jr680.with_kin_vector(kin), jr680, q, reading)
    # a 0.3 mm longer tool moves every ball centre 0.3 mm along its own flange axis
    assert longer["raw_rms_mm"] == pytest.approx(0.3, rel=1e-9)
    assert longer["raw_max_mm"] == pytest.approx(0.3, rel=1e-9)
    # by hand: the aligned residual of the two point sets
    pm = stylus(kin, q, reading)
    pt = stylus(jr680.kin_vector(), q, reading)
    rot, t = m.kabsch(pm, pt)
    dist = np.linalg.norm(pm @ rot.T + t - pt, axis=1)
    assert 0.01 < longer["aligned_rms_mm"] < longer["raw_rms_mm"]
    assert longer["aligned_rms_mm"] == pytest.approx(np.sqrt(np.mean(dist**2)) * 1e3,
                                                     rel=1e-9)
    assert longer["aligned_max_mm"] == pytest.approx(dist.max() * 1e3, rel=1e-9)
    # no reading given means reading zero
    assert m.position_error(jr680.with_kin_vector(kin), jr680, q) == \
        m.position_error(jr680.with_kin_vector(kin), jr680, q, np.zeros(20))


def test_position_error_uses_the_readings(jr680: Robot) -> None:
    """A gain error g moves each ball centre g r along its flange axis: raw error g r."""
    q = _poses(10, 17)
    reading = np.linspace(0.002, 0.012, 10)
    kin = jr680.kin_vector().copy()
    kin[I_TOOL + 3] += 0.01
    got = m.position_error(jr680.with_kin_vector(kin), jr680, q, reading)
    assert got["raw_max_mm"] == pytest.approx(0.01 * 12e-3 * 1e3, rel=1e-9)
    assert got["raw_rms_mm"] == pytest.approx(0.01 * np.sqrt(np.mean(reading**2)) * 1e3,
                                              rel=1e-9)


@pytest.mark.parametrize("name", ["d1", "tool_length", "a2", "alpha3", "indicator_gain"])
def test_predicted_error_of_one_parameter_matches_its_displacement(
        jr680: Robot, name: str) -> None:
    """One parameter with sigma s: the predicted raw RMS is s times the RMS length of its
    stylus derivative; the aligned RMS equals the Kabsch-aligned RMS of the stylus points
    moved by s along it (first order, an independent route through position_error)."""
    from calib.kinematics import KIN_NAMES

    i = KIN_NAMES.index(name)
    q = _poses(25, 13)
    reading = np.random.default_rng(14).uniform(0.003, 0.008, 25)
    kin = jr680.kin_vector()
    s = 1e-6
    cov = np.zeros((N_KIN, N_KIN))
    cov[i, i] = s**2
    got = _predicted(jr680, cov, q, reading)
    assert got["n"] == 25
    _, j_kin, _ = stylus_jacobian(kin, q, reading)
    raw = s * np.sqrt(np.mean(np.sum(j_kin[:, :, i] ** 2, axis=1))) * 1e3
    assert got["raw_rms_mm"] == pytest.approx(raw, rel=1e-9)
    moved = kin.copy()
    moved[i] += s
    actual = m.position_error(jr680.with_kin_vector(moved), jr680, q, reading)
    # second-order terms at s = 1 um: measured 3e-8 relative; 1e-5 leaves room for the
    # conditioning of the alignment and still fails a 0.1 % unit slip
    assert got["aligned_rms_mm"] == pytest.approx(actual["aligned_rms_mm"], rel=1e-5)
    if name == "d1":        # a base-z shift is rigid: nothing left after alignment
        assert got["aligned_rms_mm"] < 1e-6 * got["raw_rms_mm"]
    else:
        assert got["aligned_rms_mm"] > 0.01 * got["raw_rms_mm"]


def test_predicted_error_adds_independent_parameters_in_quadrature(jr680: Robot) -> None:
    q = _poses(25, 15)
    cov_a, cov_b = np.zeros((N_KIN, N_KIN)), np.zeros((N_KIN, N_KIN))
    cov_a[kin_index("a", 2), kin_index("a", 2)] = 4e-12
    cov_b[I_TOOL + 2, I_TOOL + 2] = 9e-12
    ea, eb = _predicted(jr680, cov_a, q), _predicted(jr680, cov_b, q)
    both = _predicted(jr680, cov_a + cov_b, q)
    for key in ("raw_rms_mm", "aligned_rms_mm"):
        assert both[key] ** 2 == pytest.approx(ea[key] ** 2 + eb[key] ** 2, rel=1e-9)


def test_rigid_basis_spans_rigid_motions_and_nothing_else() -> None:
    """Translations and small rotations of p lie in the span; a stretch does not."""
    rng = np.random.default_rng(16)
    p = rng.normal(0, 0.5, (9, 3)) + np.array([1.0, 2.0, 0.5])
    basis = m.rigid_basis(p)
    assert basis.shape == (27, 6)
    np.testing.assert_allclose(basis.T @ basis, np.eye(6), atol=1e-12)

    def residual(field: np.ndarray) -> float:
        f = field.reshape(-1)
        return float(np.linalg.norm(f - basis @ (basis.T @ f)) / np.linalg.norm(f))

    centre = np.array([0.3, -0.1, 0.2])       # about any point, not only the centroid
    for axis in np.eye(3):
        assert residual(np.tile(axis, (9, 1))) < 1e-12
        assert residual(np.cross(axis, p - centre)) < 1e-12
    assert residual(p * np.array([1.0, 0.0, 0.0])) > 0.1
