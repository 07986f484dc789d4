"""One D-H definition in the code (issue 11 item 4): the twin's MuJoCo frames are
those of :mod:`calib.kinematics`, and ``sim/`` builds no rotation of its own."""

from __future__ import annotations

import ast
from pathlib import Path

import mujoco
import numpy as np
import pytest

from calib.kinematics import I_TOOL, N_JOINTS, chain, stylus
from sim.mjcf import PLUNGER_RANGE
from sim.twin import Twin
from tests.conftest import ROOT
from tests.sim.test_twin import _twin

#: what building a rotation from angles takes: trigonometry (numpy, math, mujoco's
#: own), or a rotation library
TRIG = {"sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "asin", "acos",
        "atan", "atan2", "sinh", "cosh", "mju_axisAngle2Quat", "mju_euler2Quat"}
ROTATION_LIBRARIES = {"scipy.spatial.transform", "transforms3d", "pytransform3d",
                      "spatialmath"}


def _rotation_math(path: Path) -> list[str]:
    """Where a module computes a rotation itself: a trigonometric call, a rotation
    library, a helper named like ``rx``/``_rz``/``rot_y``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    label = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
    out = []
    for node in ast.walk(tree):
        where = f"{label}:{getattr(node, 'lineno', '?')}"
        if isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name in TRIG:
                out.append(f"{where} calls {name}")
        elif isinstance(node, ast.Import | ast.ImportFrom):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else [
                node.module or ""]
            names = [] if isinstance(node, ast.Import) else [a.name for a in node.names]
            if any(m.startswith(lib) for m in mods for lib in ROTATION_LIBRARIES):
                out.append(f"{where} imports a rotation library")
            if set(names) & TRIG:
                out.append(f"{where} imports {sorted(set(names) & TRIG)}")
        elif isinstance(node, ast.FunctionDef):
            bare = node.name.lstrip("_").lower().replace("rot_", "r").replace("rot", "r")
            if bare in {"rx", "ry", "rz"}:
                out.append(f"{where} defines {node.name}")
    return out


def test_sim_defines_no_rotation_of_its_own() -> None:
    """The twin's frames come from calib.kinematics: no module of sim/ builds a
    rotation from angles (the former ``sim/twin.py`` had ``_rx/_ry/_rz``, a second
    D-H definition)."""
    found = [hit for path in sorted((ROOT / "sim").rglob("*.py"))
             for hit in _rotation_math(path)]
    assert not found, found


def test_the_rule_sees_a_second_definition(tmp_path: Path) -> None:
    """The rule catches what it is for: the former ``_rx`` helper, a bare cos, scipy's
    Rotation."""
    bad = tmp_path / "bad.py"
    bad.write_text("import numpy as np\nfrom math import sin\n"
                   "from scipy.spatial.transform import Rotation\n"
                   "def _rx(a):\n    c, s = np.cos(a), np.sin(a)\n    return c, s\n")
    hits = " ".join(_rotation_math(bad))
    for what in ("defines _rx", "calls cos", "calls sin", "imports ['sin']",
                 "rotation library"):
        assert what in hits, hits


@pytest.mark.parametrize("profile", ["geometric-only", "default"])
def test_twin_frames_are_the_kinematic_frames(profile: str) -> None:
    """At random joint angles and plunger positions (kinematic level: ``mj_kinematics``,
    no dynamics), every body frame of the twin equals the TRUE robot's frames in
    :func:`calib.kinematics.chain` to 1e-9 (m, and per element of the rotation): link i
    is frame i-1 turned about its z axis onto the ``a`` direction of joint i (the joint
    frame; its hinge is that z axis), the flange is frame 6, and the stylus-ball site
    is :func:`calib.kinematics.stylus` at the reading ``q_plunger / (1 + g)``."""
    twin: Twin = _twin(profile, seed=3)
    m, d = twin.model, mujoco.MjData(twin.model)
    kin = twin.truth.robot.kin_vector()
    gain = kin[I_TOOL + 3]
    body = {name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            for name in [f"link{i + 1}" for i in range(N_JOINTS)] + ["flange"]}
    hinge = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"j{i + 1}")
             for i in range(N_JOINTS)]
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ball_centre")
    rng = np.random.default_rng(11)
    for _ in range(25):
        q = rng.uniform(-np.pi, np.pi, N_JOINTS)
        plunger = rng.uniform(0.0, PLUNGER_RANGE)
        d.qpos[:N_JOINTS] = q
        d.qpos[N_JOINTS] = plunger
        mujoco.mj_kinematics(m, d)
        ch = chain(kin, q[None])
        frames = ch.frames[0]                    # (7, 4, 4): base, after joints 1..6
        for i in range(N_JOINTS):
            b = body[f"link{i + 1}"]
            rot = d.xmat[b].reshape(3, 3)
            z_prev, x_a = frames[i, :3, 2], ch.x_a[0, i]
            np.testing.assert_allclose(d.xpos[b], frames[i, :3, 3], atol=1e-9)
            np.testing.assert_allclose(rot[:, 2], z_prev, atol=1e-9)
            np.testing.assert_allclose(rot[:, 0], x_a, atol=1e-9)
            np.testing.assert_allclose(rot[:, 1], np.cross(z_prev, x_a), atol=1e-9)
            np.testing.assert_allclose(d.xaxis[hinge[i]], z_prev, atol=1e-9)
            np.testing.assert_allclose(d.xanchor[hinge[i]], frames[i, :3, 3], atol=1e-9)
        f = body["flange"]
        np.testing.assert_allclose(d.xpos[f], frames[-1, :3, 3], atol=1e-9)
        np.testing.assert_allclose(d.xmat[f].reshape(3, 3), frames[-1, :3, :3], atol=1e-9)
        ball = stylus(kin, q[None], np.array([plunger / (1.0 + gain)]))[0]
        np.testing.assert_allclose(d.site_xpos[site], ball, atol=1e-9)
