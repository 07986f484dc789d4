"""What the twin's indicator senses and shows.

:class:`Probe` classifies the contacts of a compiled twin model: the stylus ball on a
face, and an arm link or the indicator body on the fixture (a collision). The
geometric plunger displacement is ``q_plunger - contact.dist / |n . a|``: the
penetration of the soft contact added back, converted from the contact normal n
(along which MuJoCo measures ``dist``) to the plunger's axis a (along which the plunger
moves); at a tilted touch ``q_plunger - dist`` would count only ``cos(tilt)`` of it.
:func:`display` turns a window of those displacements into
the value the indicator displays: the mean, divided by the span factor ``(1 + g)``,
then drift, Gaussian noise, rare outliers and quantisation (``effects`` of the
profile), and over-range when saturated.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import mujoco
import numpy as np

from calib.kinematics import N_JOINTS
from sim.mjcf import PLUNGER_RANGE
from sim.profile import Effects


@dataclass(frozen=True)
class Contact:
    """What the stylus touches now: status 'contact', 'no contact', 'multiple',
    'saturated'; the face id; the geometric plunger displacement (m)."""

    status: str
    face: str | None
    displacement: float


class Probe:
    """The stylus, the arm and the fixture of a model built by :func:`sim.mjcf.build_mjcf`
    with faces ``faces``: which geom is which, and what touches what in an ``MjData``."""

    def __init__(self, model: mujoco.MjModel, faces: Iterable[str]) -> None:
        def geom(name: str) -> int:
            return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name))

        self.model = model
        self.plunger_joint = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT,
                                                   "plunger"))
        self.plunger_q = int(model.jnt_qposadr[self.plunger_joint])
        self.ball = geom("ball")
        self.faces = {geom(f"face_{f}"): f for f in faces}
        self.links = {geom(f"link{i + 1}_geom") for i in range(N_JOINTS)} - {-1}
        self.links.add(geom("tool_geom"))

    def contact(self, data: mujoco.MjData) -> Contact:
        """The stylus contact of ``data`` as it is (contacts of its last forward pass)."""
        qp = float(data.qpos[self.plunger_q])
        axis = data.xaxis[self.plunger_joint]  # the plunger's direction of travel, world
        hits = []
        for i in range(data.ncon):
            con = data.contact[i]
            g1, g2 = int(con.geom1), int(con.geom2)
            if self.ball in (g1, g2):
                other = g2 if g1 == self.ball else g1
                if other in self.faces:
                    # dist is the penetration along the contact normal; the plunger
                    # moves along its axis: the same penetration is dist / |n . a| of
                    # plunger travel
                    cos = abs(float(np.dot(con.frame[:3], axis)))
                    hits.append((self.faces[other], float(con.dist) / max(cos, 1e-6)))
        if not hits:
            return Contact("no contact", None, max(qp, 0.0))
        disp = qp - min(h[1] for h in hits)
        if len({h[0] for h in hits}) > 1:
            return Contact("multiple", None, disp)
        if qp >= PLUNGER_RANGE - 5e-5:
            return Contact("saturated", hits[0][0], disp)
        return Contact("contact", hits[0][0], disp)

    def link_collision(self, data: mujoco.MjData) -> str | None:
        """'<link geom> hit face <id>' for the first arm or tool contact with the
        fixture in ``data``, or None."""
        for i in range(data.ncon):
            con = data.contact[i]
            g1, g2 = int(con.geom1), int(con.geom2)
            if (g1 in self.links and g2 in self.faces) or (g2 in self.links
                                                           and g1 in self.faces):
                link = g1 if g1 in self.links else g2
                face = self.faces[g2 if g1 == link else g1]
                name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, link)
                return f"{name} hit face {face}"
        return None


def display(samples: list[Contact], effects: Effects, gain: float, time: float,
            rng: np.random.Generator) -> tuple[float, Contact]:
    """The displayed value (m) of a window of contacts and the window's contact: the
    mean displacement, the status and face seen most often. ``gain`` is the indicator's
    span error g, ``time`` the sim time (s, for the drift); ``rng`` draws noise and
    outliers."""
    statuses = [c.status for c in samples]
    status = max(set(statuses), key=statuses.count)
    faces = [c.face for c in samples if c.face is not None]
    face = max(set(faces), key=faces.count) if faces else None
    c = Contact(status, face, float(np.mean([c.displacement for c in samples])))
    eff = effects
    value = c.displacement / (1.0 + gain)
    value += eff.drift_mm_per_h / 1e3 * time / 3600.0
    if eff.noise_mm > 0:
        value += rng.normal(0.0, eff.noise_mm / 1e3)
    if eff.outlier_rate > 0 and rng.random() < eff.outlier_rate:
        value += rng.choice([-1.0, 1.0]) * eff.outlier_mm / 1e3
    if eff.resolution_mm > 0:
        res = eff.resolution_mm / 1e3
        value = round(value / res) * res
    if c.status == "saturated":
        value = max(value, PLUNGER_RANGE + 1e-4)  # the display shows over-range
    return value, c
