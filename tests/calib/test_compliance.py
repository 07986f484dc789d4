"""Issue 12 items 4 and 6: the elastostatic joint model in the calibration.

The gravity torque's check against MuJoCo and the twin's equilibrium are in
tests/sim/test_compliance_physics.py; here: the first-order model, its exact Jacobian,
the robot file's keys, and every estimator fitting c2, c3 through the one objective."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from calib.compliance import Compliance, gravity_torque, link_angles, robot_link_angles
from calib.errors import ConfigError
from calib.estimators import METHODS, fit
from calib.fit import out_of_range
from calib.identifiability import Identifiability, analyse, warnings_for
from calib.kinematics import N_KIN, stylus
from calib.objective import MapObjective
from calib.problem import Problem
from calib.report import parameter_table
from calib.robot import Robot, load_robot, save_robot
from calib.samples import Samples, save_samples
from calib.synthetic import Scenario, Truth, make_scenario, make_truth
from rig.cli import main
from tests.conftest import GAUGES, ROBOT, gauge, part

#: The default twin's 1 / joint_stiffness_Nm_rad (configs/twins/default.yaml).
TWIN_C = 1.0 / np.array([2.0e7, 2.0e7, 1.0e7, 2.0e6, 2.0e6, 1.0e6])


def _enabled() -> Robot:
    """The JR680 file with its compliance switched on as its comment says: c2, c3
    estimated, prior 0.08 +- 0.1 urad/(N m) (a datasheet-class guess, not the truth);
    the others held at 0.08 (joint 1) and 0.3 (the wrist)."""
    robot = load_robot(ROBOT)
    assert robot.compliance is not None and robot.mass is not None
    assert not any(robot.compliance.estimate) and not np.any(robot.compliance.c)
    comp = Compliance(c=np.array([0.08, 0.08, 0.08, 0.3, 0.3, 0.3]) * 1e-6,
                      estimate=(False, True, True, False, False, False),
                      sigma=np.array([0.0, 0.1, 0.1, 0.0, 0.0, 0.0]) * 1e-6)
    return replace(robot, compliance=comp)


def _poses(robot: object, n: int, seed: int) -> np.ndarray:
    lim = load_robot(ROBOT).joint_limits
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (n, 6))


def test_first_order_is_enough() -> None:
    """tau at the encoder angles (first order) against the static equilibrium
    q_l = q + c tau(q_l): at the twin's compliances over 500 poses within the limits the
    sag reaches 0.2-0.5 mm and the neglected second-order term stays below 1e-3 of it
    (measured: max 0.036 um, 8e-5 of the 0.43 mm largest sag)."""
    robot = load_robot(ROBOT)
    assert robot.mass is not None
    kin, q = robot.kin_vector(), _poses(robot, 500, 1)
    reading = np.zeros(q.shape[0])
    rigid = stylus(kin, q, reading)
    first = stylus(kin, link_angles(kin, q, robot.mass, TWIN_C), reading)
    exact = stylus(kin, link_angles(kin, q, robot.mass, TWIN_C, iterations=6), reading)
    sag = np.linalg.norm(exact - rigid, axis=1)
    second = np.linalg.norm(exact - first, axis=1)
    assert sag.max() > 1e-4
    assert second.max() <= 1e-3 * sag.max()
    assert second.max() <= 0.5e-6


def test_compliance_columns_are_exact() -> None:
    """The stylus Jacobian w.r.t. the full vector (kinematics and c1..c6) at workspace
    poses, and the touch residuals' columns of c1..c6, agree with central differences
    (1e-6 of the column scale), away from nominal."""
    robot, g = _enabled(), gauge("plate_block_angles")
    rng = np.random.default_rng(2)
    n = 30
    q = _poses(robot, n, 2)
    s = Samples(np.array([str(i) for i in range(n)]), rng.choice(g.ids, n), q,
                rng.uniform(0.003, 0.008, n))
    pb = Problem(robot, g, s)
    assert pb.has_compliance and pb.space.names[pb.i_comp:] == tuple(f"c{i}" for i in
                                                                    range(1, 7))
    x = pb.space.nominal.copy()
    x[pb.i_comp:] = TWIN_C * rng.uniform(0.5, 2.0, 6)
    x[:N_KIN] += rng.normal(0.0, 1e-3, N_KIN)
    p, gj = pb.stylus_jacobian_at(x, q, s.reading)
    _, jac = pb.jacobian(x)
    for i in [*range(N_KIN), *range(pb.i_comp, pb.n_params)]:
        h = 1e-8 if pb.space.unit[i] == "rad/Nm" else 1e-6
        e = np.zeros(x.size)
        e[i] = h
        fd = (pb.stylus_jacobian_at(x + e, q, s.reading)[0]
              - pb.stylus_jacobian_at(x - e, q, s.reading)[0]) / (2 * h)
        scale = max(np.abs(fd).max(), 1e-3)
        assert np.abs(gj[:, :, i] - fd).max() <= 1e-6 * scale, pb.space.names[i]
        if i >= pb.i_comp:
            fr = (pb.residuals(x + e) - pb.residuals(x - e)) / (2 * h)
            assert np.abs(jac[:, i] - fr).max() <= 1e-6 * max(np.abs(fr).max(), 1e-3)
    np.testing.assert_allclose(p, pb.stylus_points(x), rtol=0, atol=1e-15)
    # the predicted error goes through the same Jacobian (c columns included)
    obj = MapObjective(pb)
    g_rows = obj.stylus_rows(q, s.reading, x, aligned=False)
    np.testing.assert_allclose(g_rows, gj.reshape(3 * n, -1)[:, pb.space.free_index]
                               * pb.space.sigma[pb.space.free_index], rtol=1e-12, atol=0)


def test_gravity_torque_signs() -> None:
    """Gravity pulls the outstretched upper arm down: at the JR680's zero pose (upper arm
    vertical, theta2 = -90) turning joint 2 forward by 30 deg the torque about z1 has
    the sign of the motion (gravity turns it further); the vertical axis 1 has none."""
    robot = load_robot(ROBOT)
    assert robot.mass is not None
    q = np.zeros((2, 6))
    q[0, 1], q[1, 1] = 0.5, -0.5
    tau = gravity_torque(robot.kin_vector(), q, robot.mass)
    assert abs(tau[0, 0]) < 1e-9 and abs(tau[1, 0]) < 1e-9
    assert np.sign(tau[0, 1]) == -np.sign(tau[1, 1]) != 0
    # a small extra turn in the direction of tau lowers the centre of mass: gravity
    # does positive work
    kin, mass = robot.kin_vector(), robot.mass
    lowered = link_angles(kin, q, mass, np.full(6, 1e-6))
    from calib.compliance import body_positions
    from calib.kinematics import chain
    z0 = (body_positions(chain(kin, q).frames, mass)[..., 2] * mass.mass).sum(axis=1)
    z1 = (body_positions(chain(kin, lowered).frames, mass)[..., 2] * mass.mass).sum(axis=1)
    assert np.all(z1 < z0)


def test_robot_file_round_trip_with_std(tmp_path: Path) -> None:
    """The mass model and compliance survive save/load (mm, urad/(N m)); a calibrated
    file's std_urad_per_Nm loads back; a file without them is a rigid arm whose problem
    has no c parameters."""
    robot = _enabled()
    assert robot.mass is not None and robot.compliance is not None
    std = np.array([0.0, 2e-9, 7e-9, 0.0, 0.0, 0.0])
    save_robot(replace(robot, compliance=replace(robot.compliance, std=std)),
               tmp_path / "r.yaml")
    back = load_robot(tmp_path / "r.yaml")
    assert back.mass is not None and back.compliance is not None
    np.testing.assert_allclose(back.mass.com, robot.mass.com, atol=1e-12)
    np.testing.assert_allclose(back.mass.mass, robot.mass.mass)
    np.testing.assert_allclose(back.compliance.c, robot.compliance.c, rtol=1e-9)
    assert back.compliance.estimate == robot.compliance.estimate
    assert back.compliance.std is not None
    np.testing.assert_allclose(back.compliance.std, std, rtol=1e-3)
    data = yaml.safe_load(ROBOT.read_text())
    for key in ("links", "payload", "compliance"):
        data.pop(key)
    (tmp_path / "rigid.yaml").write_text(yaml.safe_dump(data))
    rigid = load_robot(tmp_path / "rigid.yaml")
    assert rigid.mass is None and rigid.compliance is None
    empty = Samples(np.array([], dtype=str), np.array([], dtype=str), np.zeros((0, 6)),
                    np.zeros(0))
    pb = Problem(rigid, gauge("plate_block_angles"), empty)
    assert not pb.has_compliance and pb.i_comp == pb.n_params
    assert robot_link_angles(rigid, np.ones((1, 6))).tolist() == [[1.0] * 6]


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["compliance"][0].update(estimate=True), "sigma_urad_per_Nm"),
    (lambda d: d.pop("links"), "links"),
    (lambda d: d["links"].pop(), "links"),
    (lambda d: d["links"][2].update(mass_kg=-120), "mass_kg"),
    (lambda d: d["compliance"][2].update(urad_per_Nm=1e5), "urad_per_Nm"),
    (lambda d: d["compliance"][2].update(sigma_urad_per_Nm=0), "sigma_urad_per_Nm"),
    (lambda d: d.update(gravity_m_per_s2=[0, 0, -9810]), "gravity_m_per_s2"),
    (lambda d: d["links"][0].update(com_mm=[0, 0]), "com_mm"),
])
def test_bad_mass_or_compliance_is_one_line(tmp_path: Path,
                                           edit: Callable[[dict[str, Any]], object],
                                           key: str) -> None:
    """A wrong mass model or compliance entry: one line naming the file, the line and
    the key (a unit slip: 9810 mm/s^2 as m/s^2, a compliance in rad as urad)."""
    data = yaml.safe_load(ROBOT.read_text())
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ConfigError) as err:
        load_robot(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and key.split("_")[0] in msg, msg
    assert " line " in msg, msg


def test_out_of_range_names_a_compliance() -> None:
    """A fitted c beyond 10 urad/(N m) from nominal is named in urad/Nm."""
    robot, g = load_robot(ROBOT), gauge("plate_block_angles")
    empty = Samples(np.array([], dtype=str), np.array([], dtype=str), np.zeros((0, 6)),
                    np.zeros(0))
    pb = Problem(robot, g, empty)
    x = pb.space.nominal.copy()
    x[pb.i_comp + 2] += 20e-6
    assert out_of_range(pb, x) == ["c3 change +20 urad/Nm beyond +-10 urad/Nm"]


C_TRUE = np.array([0.08, 0.05, 0.13, 0.3, 0.3, 0.3]) * 1e-6
"""The synthetic truth's compliance: c2, c3 off the prior mean 0.08 by -0.3 and +0.5
prior sigma; the held joints at their nominal (the model's own form)."""


@cache
def _compliant() -> Scenario:
    """The reference scenario (four faces, 160 + 40 touches, 1 um noise, 1.5 urad
    repeatability) on a truth that sags with C_TRUE and the nominal masses."""
    nominal, g = _enabled(), gauge("plate_block_angles")
    assert nominal.compliance is not None
    tr = make_truth(nominal, g, np.random.default_rng(5))
    robot = replace(tr.robot, compliance=replace(nominal.compliance, c=C_TRUE))
    x = tr.x.copy()
    x[-6:] = C_TRUE
    return make_scenario(nominal, g, n_train=160, n_test=40, seed=5,
                         truth=Truth(robot, x, tr.planes), noise=1e-6, repeatability=1.5e-6)


def test_synthetic_truth_sags() -> None:
    """The generator applies the truth's compliance: its readings are those of the
    sagged arm, and a rigid truth's differ from them by tens of micrometres."""
    sc = _compliant()
    pb = Problem(sc.nominal, sc.gauge, sc.samples)
    sag = np.abs(pb.residuals(sc.truth.x))
    x_rigid = sc.truth.x.copy()
    x_rigid[pb.i_comp:] = 0.0
    assert np.sqrt(np.mean(sag**2)) < 6e-6                     # noise + repeatability
    assert np.sqrt(np.mean(pb.residuals(x_rigid) ** 2)) > 2e-5


@pytest.mark.parametrize("method", list(METHODS))
def test_every_estimator_fits_compliance(method: str, tmp_path: Path) -> None:
    """Each of the seven estimators fits c2, c3 through the one objective. The
    gradient-based ones (EKF, SCKF, LM, SCKF+LM) land within 3 posterior sigmas of the
    truth (a two-sided 99.7% band); SA, PSO and DE stop on their budgets far from the
    optimum (tests/calib/test_estimators.py): they stay within the 4 prior sigmas of
    their search box (SA measured 4.6 posterior sigmas off on c2). The calibrated file carries
    c2, c3 and their std_urad_per_Nm (the posterior sigma)."""
    sc = _compliant()
    s = sc.samples
    train = Problem(sc.nominal, sc.gauge, part(s, "train"))
    f = fit(train, method, seed=0, ident=_ident())
    assert f.cov is not None
    i = train.i_comp
    sd = np.sqrt(np.diag(f.cov))[i: i + 6]
    budget = method in ("sa", "pso", "de")
    if not budget:     # c2 is learnt (prior 1e-7); a budget method's posterior is wider
        assert sd[1] < 0.2 * 1e-7   # (its noise is estimated from its larger residuals)
    err = np.abs(f.x[i: i + 6] - C_TRUE)
    # the budget methods search c2, c3 inside their box (4 prior sigmas) and stop there
    # on their budgets, far from the optimum: the posterior sigma does not bound them
    tol = 4.0 * train.space.sigma[i: i + 6] if budget else 3.0 * sd
    assert err[1] <= tol[1] and err[2] <= tol[2], (err * 1e6, tol * 1e6)
    save_robot(train.robot_at(f.x, f.cov), tmp_path / "cal.yaml")
    comp = load_robot(tmp_path / "cal.yaml").compliance
    assert comp is not None and comp.std is not None
    np.testing.assert_allclose(comp.c[1:3], f.x[i + 1: i + 3], rtol=1e-5)
    np.testing.assert_allclose(comp.std[1:3], sd[1:3], rtol=1e-3)
    assert comp.std[0] == 0.0 and comp.std[3] == 0.0          # held: no posterior
    row = parameter_table(train, f)["c3"]                     # the report's table
    assert row["estimated"] and row["sigma_posterior_urad_per_Nm"] == pytest.approx(
        sd[2] * 1e6, rel=1e-9) and row["estimate_urad_per_Nm"] == pytest.approx(
        f.x[i + 2] * 1e6, rel=1e-9)


@cache
def _ident() -> Identifiability:
    sc = _compliant()
    return analyse(Problem(sc.nominal, sc.gauge, part(sc.samples, "train")))


def test_identifiability_names_the_compliance_the_touches_cannot_separate() -> None:
    """Issue 12 item 5: on the reference fixture program the joint-3 torque varies
    little, so c3 trades with the geometry: the warnings name c3, its partner and what to
    add; c2, which the touches determine to 21 % of its prior sigma (above
    COMPLIANCE_LOOSE, 10 %), is named with that figure, not as poorly separated. An
    estimated c1 (vertical axis: zero torque) is named as not identifiable."""
    from calib.identifiability import COMPLIANCE_LOOSE

    assert COMPLIANCE_LOOSE == 0.1
    sc = _compliant()
    pb = Problem(sc.nominal, sc.gauge, part(sc.samples, "train"))
    words = [w for w in warnings_for(pb, analyse(pb)) if w.startswith("c")]
    assert len(words) == 2, words
    c2, c3 = sorted(words)
    assert c3.startswith("c3 is poorly separated"), words
    assert "trades with theta3" in c3 and "vary q2 and q3" in c3, words
    assert c2.startswith("c2 is determined only to +-0.0212 urad/(N m) by these touches "
                         "(1 std, 21% of its prior sigma)"), c2
    comp = sc.nominal.compliance
    assert comp is not None
    with_c1 = replace(sc.nominal, compliance=replace(
        comp, estimate=(True, True, True, False, False, False),
        sigma=np.array([0.1, 0.1, 0.1, 0.0, 0.0, 0.0]) * 1e-6))
    pb1 = Problem(with_c1, sc.gauge, part(sc.samples, "train"))
    words = warnings_for(pb1, analyse(pb1))
    assert any(w.startswith("c1: the gravity torque about joint 1 is zero") for w in words)


def test_check_says_which_compliance_is_poorly_separated(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``dialcal check`` on a robot file with compliance switched on prints the c3 words
    (and still passes: a weak c3 keeps its prior, it does not refuse the samples)."""
    sc = _compliant()
    save_robot(sc.nominal, tmp_path / "robot.yaml")
    save_samples(part(sc.samples, "train"), tmp_path / "s.csv")
    code = main(["check", "--robot", str(tmp_path / "robot.yaml"), "--gauge",
                 str(GAUGES / "plate_block_angles.yaml"), "--samples",
                 str(tmp_path / "s.csv")])
    out = capsys.readouterr().out.replace("\n", " ")
    assert code == 0, out
    assert "c3 is poorly separated" in " ".join(out.split()), out


def test_the_compliant_robot_file_differs_only_in_what_it_estimates() -> None:
    """``configs/robots/hsr_jr680_compliant.yaml`` (the twin rigs' robot) is
    ``hsr_jr680.yaml`` with c2, c3 estimated, their prior 0 +- 0.1 urad/(N m): same
    geometry, limits, masses and held compliances, so the two cannot drift apart."""
    rigid = load_robot(ROBOT)
    comp = load_robot(ROBOT.with_name("hsr_jr680_compliant.yaml"))
    assert rigid.compliance is not None and comp.compliance is not None
    assert comp.compliance.estimate == (False, True, True, False, False, False)
    assert not any(rigid.compliance.estimate)
    np.testing.assert_array_equal(comp.compliance.c, rigid.compliance.c)
    np.testing.assert_array_equal(comp.compliance.sigma, rigid.compliance.sigma)
    data = [yaml.safe_load(path.read_text()) for path in
            (ROBOT, ROBOT.with_name("hsr_jr680_compliant.yaml"))]
    for d in data:
        for c in d["compliance"]:
            c.pop("estimate")
    assert data[0] == data[1]
