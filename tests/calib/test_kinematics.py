"""Forward kinematics against hand computation; analytic Jacobians against differences."""

from __future__ import annotations

import numpy as np
import pytest

from calib import kinematics as k
from calib.problem import Problem
from calib.robot import Robot
from calib.samples import Samples
from tests.conftest import gauge

# Table I of the paper (a3 read as -206.14449 mm), metres
A1, D1, A2, A3, D4, D6, L0 = 0.24985003, 0.6535, 0.90032123, -0.20614449, 1.03037534, 0.2006, 0.120


def test_hayati_detected_on_joint_2_only(jr680: Robot) -> None:
    assert jr680.hayati == (False, True, False, False, False, False)


@pytest.mark.parametrize(
    ("q_deg", "flange", "z6"),
    [
        # home: upper arm vertical, forearm along +x, wrist bent down
        ([0, 0, 0, 0, 0, 0], (A1 + D4, 0.0, D1 + A2 - A3 - D6), (0, 0, -1)),
        # the whole arm turned 90 deg about the base
        ([90, 0, 0, 0, 0, 0], (0.0, A1 + D4, D1 + A2 - A3 - D6), (0, 0, -1)),
        # wrist straightened (theta5 + q5 = 0): the flange continues the forearm
        ([0, 0, 0, 0, -90, 0], (A1 + D4 + D6, 0.0, D1 + A2 - A3), (1, 0, 0)),
        # upper arm turned forward to horizontal: forearm points down, flange back (-x)
        ([0, 90, 0, 0, 0, 0], (A1 + A2 - A3 - D6, 0.0, D1 - D4), (-1, 0, 0)),
    ],
)
def test_forward_kinematics_matches_hand_computation(
    jr680: Robot, q_deg: list[float], flange: tuple[float, ...], z6: tuple[float, ...]
) -> None:
    q = np.radians(np.array([q_deg], dtype=float))
    t = k.flange(jr680.kin_vector(), q)[0]
    np.testing.assert_allclose(t[:3, 3], flange, atol=1e-9)
    np.testing.assert_allclose(t[:3, 2], z6, atol=1e-9)
    # stylus at reading 0 lies L0 along the flange axis
    p = k.stylus(jr680.kin_vector(), q, np.zeros(1))[0]
    np.testing.assert_allclose(p, np.array(flange) + L0 * np.array(z6), atol=1e-9)


def _reference_dh(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Eq. (1) of the paper, element by element."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                     [0, sa, ca, d], [0, 0, 0, 1.0]])


def test_forward_kinematics_matches_paper_eq1_at_random_poses(jr680: Robot) -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform(-2, 2, (25, 6))
    t = k.flange(jr680.kin_vector(), q)
    for n in range(q.shape[0]):
        ref = np.eye(4)
        for i in range(6):
            theta, d, a, alpha, _ = jr680.dh[i]
            ref = ref @ _reference_dh(theta + q[n, i], d, a, alpha)
        np.testing.assert_allclose(t[n], ref, atol=1e-12)


def _perturbed(jr680: Robot, rng: np.random.Generator) -> np.ndarray:
    kin = jr680.kin_vector() + rng.normal(0, 0.01, k.N_KIN)
    kin[k.I_TOOL : k.I_TOOL + 2] = (0.01, -0.02)  # off-axis stylus: every column non-zero
    return kin


def test_stylus_jacobian_matches_central_differences(jr680: Robot) -> None:
    rng = np.random.default_rng(5)
    kin = _perturbed(jr680, rng)
    q = rng.uniform(-1.5, 1.5, (30, 6))
    reading = rng.uniform(0.003, 0.008, 30)
    _, j_kin, j_q = k.stylus_jacobian(kin, q, reading)
    h = 1e-6
    for i in range(k.N_KIN):
        e = np.zeros(k.N_KIN)
        e[i] = h
        fd = (k.stylus(kin + e, q, reading) - k.stylus(kin - e, q, reading)) / (2 * h)
        scale = max(np.abs(fd).max(), 1e-3)
        assert np.abs(j_kin[:, :, i] - fd).max() / scale <= 1e-6, k.KIN_NAMES[i]
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        fd = (k.stylus(kin, q + e, reading) - k.stylus(kin, q - e, reading)) / (2 * h)
        assert np.abs(j_q[:, :, i] - fd).max() / np.abs(fd).max() <= 1e-6


def test_residual_jacobian_matches_central_differences(jr680: Robot) -> None:
    rng = np.random.default_rng(6)
    g = gauge("plate_block_angles")
    n = 40
    s = Samples(np.array([str(i) for i in range(n)]), rng.choice(g.ids, n),
                rng.uniform(-1.5, 1.5, (n, 6)), rng.uniform(0.003, 0.008, n))
    pb = Problem(jr680, g, s)
    x = pb.space.nominal.copy()
    x[: k.N_KIN] = _perturbed(jr680, rng)
    x[k.N_KIN : pb.i_comp] += rng.normal(0, 0.01, pb.i_comp - k.N_KIN)
    # the compliances (rad/(N m)) by a few of their prior sigmas (1e-7)
    x[pb.i_comp :] += rng.normal(0, 3e-7, x.size - pb.i_comp)
    r, jac = pb.jacobian(x)
    np.testing.assert_array_equal(r, pb.residuals(x))
    for i in range(x.size):
        e = np.zeros(x.size)
        h = 1e-6 if pb.space.unit[i] != "rad/Nm" else 1e-8
        e[i] = h
        fd = (pb.residuals(x + e) - pb.residuals(x - e)) / (2 * h)
        scale = max(np.abs(fd).max(), 1e-3)
        assert np.abs(jac[:, i] - fd).max() / scale <= 1e-6, pb.space.names[i]


def test_tied_face_residual_is_distance_to_its_own_surface(jr680: Robot) -> None:
    """A touch on the block top is scored against plate + 100 mm, not against the plate."""
    g = gauge("plate_block_angles")
    q = np.radians([[0, 20, -10, 0, -60, 0]])
    s = Samples(np.array(["a", "b"]), np.array(["plate", "block_top"]), np.repeat(q, 2, 0),
                np.zeros(2))
    pb = Problem(jr680, g, s)
    r = pb.residuals(pb.space.nominal)
    assert r[0] - r[1] == pytest.approx(0.100, abs=1e-12)


# ---- contracts the mutation run (benchmarks/mutation.py) found untested -------------


def test_kin_index_names_the_parameter_it_indexes() -> None:
    """kin_index(field, joint) is the position of '<field><joint>' in KIN_NAMES."""
    for joint in range(1, k.N_JOINTS + 1):
        for field in k.DH_FIELDS:
            assert k.KIN_NAMES[k.kin_index(field, joint)] == f"{field}{joint}"


@pytest.mark.parametrize(("shape_a", "shape_b"), [((4, 3), (3,)), ((3,), (4, 3)),
                                                  ((2, 1, 3), (5, 3))])
def test_cross_broadcasts_like_numpy(shape_a: tuple[int, ...], shape_b: tuple[int, ...]) -> None:
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=shape_a), rng.normal(size=shape_b)
    np.testing.assert_allclose(k.cross(a, b), np.cross(a, b), atol=1e-15)


def test_reading_moves_the_stylus_up_the_flange_axis_by_its_gain(jr680: Robot) -> None:
    """p(r) = p(0) - (1 + g) r z6: a reading of r pushes the ball centre r (1 + g) back
    along the plunger axis (the tool model of calib.kinematics)."""
    kin = jr680.kin_vector().copy()
    kin[k.I_TOOL + 3] = 0.05                      # a large gain error, so (1 + g) shows
    rng = np.random.default_rng(8)
    q = rng.uniform(-1.5, 1.5, (10, 6))
    reading = rng.uniform(0.002, 0.012, 10)
    z6 = k.flange(kin, q)[:, :3, 2]
    expected = k.stylus(kin, q, np.zeros(10)) - (1.05 * reading)[:, None] * z6
    np.testing.assert_allclose(k.stylus(kin, q, reading), expected, atol=1e-12)
    p, _, _ = k.stylus_jacobian(kin, q, reading)
    np.testing.assert_allclose(p, expected, atol=1e-12)


def test_stylus_many_equals_one_stylus_call_per_vector(jr680: Robot) -> None:
    """The batched chain (populations, cubature points) agrees with K separate calls."""
    rng = np.random.default_rng(9)
    kins = jr680.kin_vector() + rng.normal(0, 0.01, (4, k.N_KIN))
    q = rng.uniform(-1.5, 1.5, (7, 6))
    reading = rng.uniform(0.003, 0.008, 7)
    many = k.stylus_many(kins, q, reading)
    assert many.shape == (4, 7, 3)
    for i in range(4):
        np.testing.assert_allclose(many[i], k.stylus(kins[i], q, reading), atol=1e-13)


def test_a_single_pose_may_be_given_as_a_vector(jr680: Robot) -> None:
    q = np.radians([10.0, 20, -30, 40, -50, 60])
    np.testing.assert_array_equal(k.flange(jr680.kin_vector(), q),
                                  k.flange(jr680.kin_vector(), q[None]))
