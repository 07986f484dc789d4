"""The parameter space and residual views of calib.problem, by hand (the mutation run of
benchmarks/mutation.py found these contracts untested)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.errors import DataError, ProblemError
from calib.gauge import load_gauge
from calib.kinematics import KIN_NAMES, N_KIN, stylus
from calib.problem import SIGMA_PERPENDICULAR, Prior, Problem, kinematic_mask
from calib.robot import Robot
from calib.samples import Samples
from tests.conftest import GAUGES, gauge


def _samples(n: int, seed: int, faces: tuple[str, ...] = ("plate", "block_top", "angle_a",
                                                             "angle_b")) -> Samples:
    rng = np.random.default_rng(seed)
    return Samples(np.array([f"s{i}" for i in range(n)]), rng.choice(np.array(faces), n),
                   rng.uniform(-1.5, 1.5, (n, 6)), rng.uniform(0.003, 0.008, n))


def _problem(jr680: Robot, n: int = 12, seed: int = 1, prior: Prior | None = None,
             noise: float = 5e-6, fix: tuple[str, ...] = ()) -> Problem:
    return Problem(jr680, gauge("plate_block_angles"), _samples(n, seed),
                   prior=prior or Prior(), noise=noise, fix=fix)


def test_parameter_space_names_units_sigmas_and_mask(jr680: Robot) -> None:
    prior = Prior(length=2e-3, angle=1e-3, gain=3e-4)
    pb = _problem(jr680, prior=prior)
    sp = pb.space
    # kinematics, then three per root face (block_top is tied to the plate: no own ones)
    faces = ("plate", "angle_a", "angle_b")
    # then the joint compliances c1..c6: the JR680 file has a compliance block, held at 0
    # with a 0.1 urad/(N m) prior
    comp = tuple(f"c{i}" for i in range(1, 7))
    assert sp.names == KIN_NAMES + tuple(f"{f}.{x}" for f in faces
                                         for x in ("tilt_u", "tilt_v", "offset")) + comp
    assert pb.n_params == N_KIN + 9 + 6
    for i, name in enumerate(sp.names):
        field = name.rstrip("0123456789")
        if field == "c":
            assert (sp.unit[i], sp.sigma[i]) == ("rad/Nm", pytest.approx(1e-7)), name
        elif field in ("d", "a", "tool_x", "tool_y", "tool_length"):
            assert (sp.unit[i], sp.sigma[i]) == ("m", 2e-3), name
        elif field in ("theta", "alpha", "beta"):
            assert (sp.unit[i], sp.sigma[i]) == ("rad", 1e-3), name
        elif name == "indicator_gain":
            assert (sp.unit[i], sp.sigma[i]) == ("1", 3e-4)
        elif name.endswith(".offset"):        # the gauge file's prior: 5 mm, 0.5 deg
            assert (sp.unit[i], sp.sigma[i]) == ("m", pytest.approx(5e-3)), name
        else:
            assert (sp.unit[i], sp.sigma[i]) == ("rad", pytest.approx(np.radians(0.5))), name
    np.testing.assert_array_equal(sp.nominal[:N_KIN], jr680.kin_vector())
    np.testing.assert_array_equal(sp.nominal[N_KIN:], 0.0)
    held = {n for n, f in zip(sp.names, sp.free, strict=True) if not f}
    assert held == {"d2", "beta1", "beta3", "beta4", "beta5", "beta6", *comp}
    assert sp.free_names == tuple(n for n in sp.names if n not in held)


def test_kinematic_mask_without_hayati_joints(jr680: Robot) -> None:
    mask = kinematic_mask(jr680.with_hayati((False,) * 6))
    held = {KIN_NAMES[i] for i in np.flatnonzero(~mask)}
    assert held == {f"beta{j}" for j in range(1, 7)}


def test_fixed_names_are_held_and_unknown_ones_refused(jr680: Robot) -> None:
    pb = _problem(jr680, fix=("tool_x", "plate.offset"))
    assert "tool_x" not in pb.space.free_names
    assert "plate.offset" not in pb.space.free_names
    assert "tool_y" in pb.space.free_names
    with pytest.raises(ProblemError, match="cannot fix unknown parameter 'nope'") as err:
        _problem(jr680, fix=("nope",))
    assert "(known: theta1, d1, a1, alpha1, beta1, theta2," in str(err.value)


@pytest.mark.parametrize("noise", [0.0, -1e-6])
def test_noise_must_be_positive(jr680: Robot, noise: float) -> None:
    with pytest.raises(ProblemError, match="noise must be positive"):
        _problem(jr680, noise=noise)


def test_unknown_face_is_a_data_error_naming_the_sample(jr680: Robot) -> None:
    s = _samples(3, 2)
    s.face[1] = "lid"
    with pytest.raises(DataError, match="sample s1: unknown face 'lid'") as err:
        Problem(jr680, gauge("plate_block_angles"), s)
    assert str(err.value).endswith(
        "(gauge plate_block_angles has: plate, block_top, angle_a, angle_b)")


def test_prior_scaled_coordinates_round_trip(jr680: Robot) -> None:
    sp = _problem(jr680).space
    z = np.random.default_rng(3).normal(size=sp.free_index.size)
    x = sp.x_from_z(z)
    idx = sp.free_index
    np.testing.assert_allclose(x[idx], sp.nominal[idx] + sp.sigma[idx] * z, rtol=1e-15)
    held = np.flatnonzero(~sp.free)
    np.testing.assert_array_equal(x[held], sp.nominal[held])
    np.testing.assert_allclose(sp.z_from_x(x), z, rtol=1e-9, atol=1e-12)


def test_display_units(jr680: Robot) -> None:
    sp = _problem(jr680).space
    assert sp.display(sp.names.index("a1"), 0.25) == (250.0, "mm")
    value, unit = sp.display(sp.names.index("alpha1"), np.pi / 2)
    assert (value, unit) == (pytest.approx(90.0, rel=1e-12), "deg")
    value, unit = sp.display(sp.names.index("indicator_gain"), 2.5e-4)
    assert (value, unit) == (pytest.approx(250.0, rel=1e-12), "ppm")


def test_face_planes_put_every_face_where_its_parameters_say(jr680: Robot) -> None:
    pb = _problem(jr680)
    x = pb.space.nominal.copy()
    planes = pb.face_planes(x)
    # nominal: the gauge file's planes; the block top 100 mm above the plate
    np.testing.assert_allclose(planes["plate"][0], [0, 0, 1], atol=1e-15)
    assert planes["plate"][1] == pytest.approx(0.400)
    np.testing.assert_allclose(planes["block_top"][0], [0, 0, 1], atol=1e-15)
    assert planes["block_top"][1] == pytest.approx(0.500)
    # the plate raised 2 mm and tilted: the tied block top follows it exactly
    x[pb.space.names.index("plate.offset")] = 2e-3
    x[pb.space.names.index("plate.tilt_u")] = 1e-3
    planes = pb.face_planes(x)
    n = np.array([1e-3, 0, 1]) / np.hypot(1e-3, 1)
    np.testing.assert_allclose(planes["plate"][0], n, atol=1e-15)
    assert planes["plate"][1] == pytest.approx(n @ [1.4, 0, 0.4] + 2e-3, abs=1e-15)
    np.testing.assert_allclose(planes["block_top"][0], n, atol=1e-15)
    assert planes["block_top"][1] == pytest.approx(planes["plate"][1] + 0.100, abs=1e-15)


def test_residual_is_signed_distance_to_the_face_plane_less_the_ball(jr680: Robot) -> None:
    """Against face_planes and the stylus points, by hand, at a perturbed x."""
    pb = _problem(jr680, n=16, seed=4)
    rng = np.random.default_rng(5)
    x = pb.space.nominal.copy()
    x[:N_KIN] += rng.normal(0, 1e-3, N_KIN)
    n_face = 9                                      # the compliances stay 0: rigid
    x[N_KIN:N_KIN + n_face] += rng.normal(0, 1e-3, n_face)
    planes = pb.face_planes(x)
    p = pb.stylus_points(x)
    np.testing.assert_array_equal(p, stylus(x[:N_KIN], pb.samples.q, pb.samples.reading))
    want = np.array([planes[str(f)][0] @ p[i] - planes[str(f)][1]
                     for i, f in enumerate(pb.samples.face)]) - jr680.tool.ball_radius
    np.testing.assert_allclose(pb.residuals(x), want, atol=1e-13)
    np.testing.assert_allclose(pb.jacobian(x)[0], want, atol=1e-13)


def test_residuals_many_equals_one_call_per_vector(jr680: Robot) -> None:
    pb = _problem(jr680, n=15, seed=6)
    rng = np.random.default_rng(7)
    xs = pb.space.nominal + rng.normal(0, 1e-3, (3, pb.n_params))
    many = pb.residuals_many(xs)
    assert many.shape == (3, 15)
    rows = np.array([4, 0, 9])
    some = pb.residuals_many(xs, rows)
    for k in range(3):
        np.testing.assert_allclose(many[k], pb.residuals(xs[k]), atol=1e-13)
        np.testing.assert_allclose(some[k], pb.residuals(xs[k])[rows], atol=1e-13)


def test_views_of_the_problem(jr680: Robot) -> None:
    pb = _problem(jr680, n=10, seed=8)
    x = pb.space.nominal.copy()
    x[KIN_NAMES.index("a1")] += 1e-3
    assert pb.robot_at(x).kin_vector()[KIN_NAMES.index("a1")] == pytest.approx(
        jr680.kin_vector()[KIN_NAMES.index("a1")] + 1e-3)
    other = _samples(4, 9)
    held = pb.with_samples(other)
    assert held.samples is other and held.space.names == pb.space.names
    np.testing.assert_allclose(held.residuals(x), Problem(jr680, pb.gauge, other).residuals(x))


@pytest.mark.parametrize("faces", [["angle_a", "block_top"], ["block_top", "angle_a"]])
def test_perpendicular_constraint_on_a_tied_face_and_a_later_root(
        jr680: Robot, tmp_path: Path, faces: list[str]) -> None:
    """angle_a (the second root face) perpendicular to block_top (tied to the plate), in
    either order: the row is n_angle_a . n_plate / sigma_perp, its Jacobian lands in the
    columns of those two roots and matches central differences."""
    data = yaml.safe_load((GAUGES / "plate_block_angles.yaml").read_text())
    data["constraints"].append({"type": "perpendicular", "faces": faces})
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(data))
    pb = Problem(jr680, load_gauge(path), _samples(4, 10))
    rng = np.random.default_rng(11)
    x = pb.space.nominal.copy()
    x[N_KIN:] += rng.normal(0, 1e-3, x.size - N_KIN)
    res, jac = pb.constraint_residuals(x)
    planes = pb.face_planes(x)
    assert res[0] == pytest.approx(
        float(planes["angle_a"][0] @ planes["plate"][0]) / SIGMA_PERPENDICULAR, rel=1e-12)
    names = pb.space.names
    touched = {names[i] for i in np.flatnonzero(jac[0])}
    assert touched == {"plate.tilt_u", "plate.tilt_v", "angle_a.tilt_u", "angle_a.tilt_v"}
    h = 1e-7
    for i in range(N_KIN, x.size):
        e = np.zeros(x.size)
        e[i] = h
        fd = (pb.constraint_residuals(x + e)[0] - pb.constraint_residuals(x - e)[0]) / (2 * h)
        np.testing.assert_allclose(jac[:, i], fd, rtol=1e-5, atol=1e-3, err_msg=names[i])
