"""The point-on-plane calibration problem: parameters, residuals, analytic Jacobian.

One signed residual per touch: the distance of the stylus-ball centre from its face's
surface, minus the ball radius, in metres (positive = outside the material).

Faces. A co-estimated face is parameterised by two small tilts ``(tu, tv)`` of its normal
about the nominal one and an offset ``delta`` along it, measured at the face's nominal
point ``p0`` (so tilt and offset are not coupled through a lever arm to the base origin):

    n = (n0 + tu u + tv v) / |n0 + tu u + tv v|,      surface: n . (x - p0) = delta.

Never a point plus an un-normalised normal (that has 6 numbers for a 3-DOF plane and a
trivial zero at normal -> 0; NOTES.md). Constraints:

- ``parallel`` (a, b, separation): an EXACT reparameterisation. Face b has no
  parameters of its own; its surface is ``n_a . (x - p0_a) = delta_a + separation`` and
  its outward normal ``+-n_a``. A known separation is what fixes scale.
- ``perpendicular`` (a, b): a STIFF pseudo-residual ``(n_a . n_b) / sigma_perp`` with
  ``sigma_perp`` = 1 urad, appended to the weighted residual vector.

Parameters. One full vector ``x`` (SI) of the kinematic parameters of
:mod:`calib.kinematics` followed by three per root face, with a boolean mask of what is
estimated and a Gaussian prior (nominal, sigma) per parameter (pybotics style).
Compliance. When the robot file has a mass model and a ``compliance:`` block
(:mod:`calib.compliance`), six parameters ``c1..c6`` (rad/(N m)) follow the faces, each
estimated where the file says ``estimate: true`` with the file's prior sigma. The stylus
is then evaluated at the link angles ``q + c tau(q)``, the gravity torque ``tau`` taken
at the encoder angles on the NOMINAL geometry and mass model once per problem (the
geometry's errors change tau by ~1e-3 of itself, i.e. the sag by ~0.1 um), so the
residual's Jacobian columns of the c_i are exact: ``n . (dp/dq_i) tau_i``.

Estimators work in prior-scaled coordinates ``z = (x - x_nominal)[free] / sigma[free]``
so that the problem is well conditioned and the prior is ``|z|^2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from calib.compliance import gravity_torque
from calib.errors import DataError, ProblemError
from calib.gauge import Gauge
from calib.kinematics import (
    DH_FIELDS,
    I_TOOL,
    KIN_IS_ANGLE,
    KIN_IS_LENGTH,
    KIN_NAMES,
    N_JOINTS,
    N_KIN,
    FloatArray,
    stylus,
    stylus_jacobian,
    stylus_jacobian_c,
    stylus_many,
)
from calib.robot import Robot
from calib.samples import Samples

FACE_FIELDS = ("tilt_u", "tilt_v", "offset")
SIGMA_PERPENDICULAR = 1e-6


@dataclass(frozen=True)
class Prior:
    """Prior standard deviations (SI) of the kinematic parameters.

    Defaults: 1 mm on lengths, 0.1 deg on angles, 2e-4 on the indicator gain (a 12.7 mm
    indicator is typically good to +-3 um over its span). Face placement sigmas come
    from the gauge file (``prior:``), defaults 5 mm and 0.5 deg.
    """

    length: float = 1e-3
    angle: float = float(np.radians(0.1))
    gain: float = 2e-4


@dataclass(frozen=True)
class ParamSpace:
    """The full parameter vector: names, units, nominal values, prior and mask.

    Attributes:
        names: (P,) parameter names, e.g. 'theta1', 'beta2', 'tool_length', 'plate.offset'.
        nominal: (P,) SI nominal values (the prior mean).
        sigma: (P,) SI prior standard deviations.
        free: (P,) bool, estimated or held at nominal.
        unit: (P,) 'm', 'rad', '1' or 'rad/Nm' (the unit of each parameter in SI).
    """

    names: tuple[str, ...]
    nominal: FloatArray
    sigma: FloatArray
    free: NDArray[np.bool_]
    unit: tuple[str, ...]

    @property
    def free_index(self) -> NDArray[np.intp]:
        """Indices of estimated parameters."""
        return np.flatnonzero(self.free)

    @property
    def free_names(self) -> tuple[str, ...]:
        """Names of estimated parameters."""
        return tuple(self.names[i] for i in self.free_index)

    def x_from_z(self, z: FloatArray) -> FloatArray:
        """Full SI vector from prior-scaled free coordinates z (n_free,)."""
        x = self.nominal.copy()
        idx = self.free_index
        x[idx] = self.nominal[idx] + self.sigma[idx] * z
        return x

    def z_from_x(self, x: FloatArray) -> FloatArray:
        """Prior-scaled free coordinates of a full SI vector."""
        idx = self.free_index
        return (x[idx] - self.nominal[idx]) / self.sigma[idx]

    def display(self, i: int, value: float) -> tuple[float, str]:
        """A value of parameter i in display units (mm, deg, ppm)."""
        u = self.unit[i]
        if u == "m":
            return value * 1e3, "mm"
        if u == "rad":
            return float(np.degrees(value)), "deg"
        if u == "rad/Nm":
            return value * 1e6, "urad_per_Nm"
        return value * 1e6, "ppm"


@dataclass(frozen=True)
class FaceMap:
    """Per-sample face geometry (arrays over the N samples).

    Attributes:
        root: (N,) index of the root face (the one whose parameters apply).
        sign: (N,) +1, or -1 where a tied face's normal opposes its root's.
        separation: (N,) m, 0 or the separation of a tied face from its root.
    """

    root: NDArray[np.intp]
    sign: FloatArray
    separation: FloatArray


def kinematic_mask(robot: Robot) -> NDArray[np.bool_]:
    """Default estimated kinematic parameters: theta, a, alpha every joint; d except on
    Hayati joints, beta only on Hayati joints; the tool offsets, length and gain."""
    mask = np.zeros(N_KIN, dtype=bool)
    for j in range(N_JOINTS):
        for k, f in enumerate(DH_FIELDS):
            if f == "d":
                mask[j * 5 + k] = not robot.hayati[j]
            elif f == "beta":
                mask[j * 5 + k] = robot.hayati[j]
            else:
                mask[j * 5 + k] = True
    mask[I_TOOL:] = True
    return mask


@dataclass
class Problem:
    """Touches on gauge faces + a nominal robot -> residuals and Jacobians.

    Args:
        robot: the nominal robot (prior mean of the kinematic parameters).
        gauge: the nominal gauge.
        samples: the touches this problem scores.
        prior: kinematic prior sigmas.
        noise: assumed standard deviation of one residual (m): indicator noise plus
            repeatability along the normal. Weights the data against the prior.
        fix: parameter names to hold at nominal on top of the default mask.
    """

    robot: Robot
    gauge: Gauge
    samples: Samples
    prior: Prior = field(default_factory=Prior)
    noise: float = 5e-6
    fix: tuple[str, ...] = ()
    space: ParamSpace = field(init=False)
    faces: FaceMap = field(init=False)
    roots: tuple[int, ...] = field(init=False)
    i_comp: int = field(init=False)
    """Index of c1 in the full vector (the end of the face parameters)."""
    tau: FloatArray | None = field(init=False, repr=False)
    """(N, 6) N m gravity torques of the touches (nominal geometry, encoder angles), or
    None without compliance."""
    _n0: FloatArray = field(init=False, repr=False)
    _u: FloatArray = field(init=False, repr=False)
    _v: FloatArray = field(init=False, repr=False)
    _p0: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.noise > 0:
            raise ProblemError(f"noise must be positive (m), got {self.noise}")
        gauge = self.gauge
        tied = {p.b: p for p in gauge.parallel}
        self.roots = tuple(i for i, f in enumerate(gauge.faces) if f.id not in tied)
        root_pos = {gauge.faces[i].id: k for k, i in enumerate(self.roots)}
        names = list(KIN_NAMES)
        unit = ["m" if KIN_IS_LENGTH[i] else "rad" if KIN_IS_ANGLE[i] else "1"
                for i in range(N_KIN)]
        kin_sigma = np.where(KIN_IS_LENGTH, self.prior.length,
                             np.where(KIN_IS_ANGLE, self.prior.angle, self.prior.gain))
        sigma = list(kin_sigma)
        free = list(kinematic_mask(self.robot))
        nominal = list(self.robot.kin_vector())
        for i in self.roots:
            f = gauge.faces[i]
            for fld in FACE_FIELDS:
                names.append(f"{f.id}.{fld}")
                unit.append("m" if fld == "offset" else "rad")
                sigma.append(gauge.prior_offset if fld == "offset" else gauge.prior_tilt)
                free.append(not f.known)
                nominal.append(0.0)
        self.i_comp = len(names)
        comp, mass = self.robot.compliance, self.robot.mass
        self.tau = None
        if comp is not None and mass is not None:
            for i in range(N_JOINTS):
                names.append(f"c{i + 1}")
                unit.append("rad/Nm")
                # a held c_i keeps a nominal scale so that z stays finite
                sigma.append(comp.sigma[i] if comp.sigma[i] > 0 else 1e-7)
                free.append(comp.estimate[i])
                nominal.append(comp.c[i])
            self.tau = gravity_torque(self.robot.kin_vector(), self.samples.q, mass)
        free_arr = np.array(free, dtype=bool)
        for name in self.fix:
            if name not in names:
                raise ProblemError(f"cannot fix unknown parameter '{name}' "
                                   f"(known: {', '.join(names)})")
            free_arr[names.index(name)] = False
        self.space = ParamSpace(
            names=tuple(names),
            nominal=np.array(nominal, dtype=float),
            sigma=np.array(sigma, dtype=float),
            free=free_arr,
            unit=tuple(unit),
        )
        self.faces = self._face_map(self.samples, root_pos)
        root_faces = [gauge.faces[i] for i in self.roots]
        self._n0 = np.array([f.normal for f in root_faces]).reshape(-1, 3)
        self._u = np.array([f.u for f in root_faces]).reshape(-1, 3)
        self._v = np.array([f.v for f in root_faces]).reshape(-1, 3)
        self._p0 = np.array([f.point for f in root_faces]).reshape(-1, 3)

    def _face_map(self, samples: Samples, root_pos: dict[str, int]) -> FaceMap:
        gauge = self.gauge
        ids = gauge.ids
        n = len(samples)
        root = np.empty(n, dtype=np.intp)
        sign = np.ones(n)
        sep = np.zeros(n)
        lookup: dict[str, tuple[int, float, float]] = {}
        for fid in ids:
            if fid in root_pos:
                lookup[fid] = (root_pos[fid], 1.0, 0.0)
        for p in gauge.parallel:
            a, b = gauge.faces[gauge.index(p.a)], gauge.faces[gauge.index(p.b)]
            lookup[p.b] = (root_pos[p.a], float(np.sign(a.normal @ b.normal)), p.separation)
        for k in range(n):
            fid = str(samples.face[k])
            if fid not in lookup:
                raise DataError(
                    f"sample {samples.sample_id[k]!s}: unknown face '{fid}' "
                    f"(gauge {gauge.name} has: {', '.join(ids)})"
                )
            root[k], sign[k], sep[k] = lookup[fid]
        return FaceMap(root=root, sign=sign, separation=sep)

    # ----------------------------------------------------------------- views
    def with_samples(self, samples: Samples) -> Problem:
        """The same parameter space scoring other touches (e.g. the held-out ones)."""
        return replace(self, samples=samples)

    @property
    def n_params(self) -> int:
        """Length of the full parameter vector."""
        return len(self.space.names)

    @property
    def has_compliance(self) -> bool:
        """True when the parameters include the joint compliances c1..c6."""
        return self.tau is not None

    def link_q(self, x: FloatArray) -> FloatArray:
        """Link angles (N, 6) rad of the touches under x: ``q + c tau`` (the encoder
        angles without compliance)."""
        if self.tau is None:
            return self.samples.q
        return self.samples.q + x[self.i_comp: self.i_comp + N_JOINTS] * self.tau

    def torques(self, q: FloatArray) -> FloatArray | None:
        """Gravity torques (E, 6) N m at other encoder angles q (E, 6) rad, as the touches'
        (nominal geometry and mass model), or None without compliance."""
        if self.tau is None or self.robot.mass is None:
            return None
        return gravity_torque(self.robot.kin_vector(), q, self.robot.mass)

    def stylus_jacobian_at(self, x: FloatArray, q: FloatArray, reading: FloatArray
                           ) -> tuple[FloatArray, FloatArray]:
        """Stylus points (E, 3) m under x at encoder angles q (E, 6) rad, readings (E,) m,
        and their Jacobian (E, 3, P) w.r.t. the full vector (zero on the faces)."""
        tau = self.torques(q)
        if tau is None:
            p, j_kin, _ = stylus_jacobian(x[:N_KIN], q, reading)
        else:
            p, j_kin, j_c = stylus_jacobian_c(x[:N_KIN], q, reading, tau,
                                              x[self.i_comp: self.i_comp + N_JOINTS])
        g = np.zeros((p.shape[0], 3, self.n_params))
        g[:, :, :N_KIN] = j_kin
        if tau is not None:
            g[:, :, self.i_comp: self.i_comp + N_JOINTS] = j_c
        return p, g

    def face_normals(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Root-face normals (F, 3) and their derivatives d n / d(tu, tv): (F, 2, 3)."""
        n0, u, v = self._n0, self._u, self._v
        par = x[N_KIN: self.i_comp].reshape(len(self.roots), 3)
        m = n0 + par[:, :1] * u + par[:, 1:2] * v
        norm = np.linalg.norm(m, axis=1, keepdims=True)
        n = m / norm
        dn_u = (u - n * np.sum(n * u, axis=1, keepdims=True)) / norm
        dn_v = (v - n * np.sum(n * v, axis=1, keepdims=True)) / norm
        return n, np.stack([dn_u, dn_v], axis=1)

    def face_planes(self, x: FloatArray) -> dict[str, tuple[FloatArray, float]]:
        """Every face's surface as (unit outward normal (3,), c) with n . x = c (SI)."""
        n, _ = self.face_normals(x)
        par = x[N_KIN: self.i_comp].reshape(len(self.roots), 3)
        out: dict[str, tuple[FloatArray, float]] = {}
        pos = {self.gauge.faces[i].id: k for k, i in enumerate(self.roots)}
        for fid, k in pos.items():
            f = self.gauge.faces[self.roots[k]]
            out[fid] = (n[k], float(n[k] @ f.point + par[k, 2]))
        for p in self.gauge.parallel:
            k = pos[p.a]
            a = self.gauge.faces[self.roots[k]]
            b = self.gauge.faces[self.gauge.index(p.b)]
            s = float(np.sign(a.normal @ b.normal))
            c = float(n[k] @ a.point + par[k, 2] + p.separation)
            out[p.b] = (s * n[k], s * c)
        return out

    def _point_terms(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        p0 = self._p0[self.faces.root]
        offset = x[N_KIN: self.i_comp].reshape(len(self.roots), 3)[self.faces.root, 2]
        return p0, offset, self.faces.sign

    def residuals(self, x: FloatArray) -> FloatArray:
        """Signed touch residuals (N,) m for the full parameter vector x (P,)."""
        kin = x[:N_KIN]
        p = stylus(kin, self.link_q(x), self.samples.reading)
        n, _ = self.face_normals(x)
        nk = n[self.faces.root]
        p0, offset, sign = self._point_terms(x)
        dist = np.sum(nk * (p - p0), axis=1) - offset - self.faces.separation
        return sign * dist - self.robot.tool.ball_radius

    def residuals_many(self, xs: FloatArray, rows: NDArray[np.intp] | slice | None = None
                       ) -> FloatArray:
        """Residuals (K, n) m of K full parameter vectors xs (K, P) at once, for the touches
        ``rows`` (default all): one batched forward-kinematics call."""
        sel = slice(None) if rows is None else rows
        q, reading = self.samples.q[sel], self.samples.reading[sel]
        root, sign = self.faces.root[sel], self.faces.sign[sel]
        sep = self.faces.separation[sel]
        if self.tau is not None:
            q = q + xs[:, None, self.i_comp: self.i_comp + N_JOINTS] * self.tau[sel][None]
            p = stylus(xs[:, None, :N_KIN], q, reading)                  # (K, n, 3)
        else:
            p = stylus_many(xs[:, :N_KIN], q, reading)                 # (K, n, 3)
        k = xs.shape[0]
        par = xs[:, N_KIN: self.i_comp].reshape(k, len(self.roots), 3)
        m = (self._n0[None] + par[:, :, :1] * self._u[None] + par[:, :, 1:2] * self._v[None])
        n = m / np.linalg.norm(m, axis=2, keepdims=True)             # (K, F, 3)
        nk = n[:, root]                                               # (K, n, 3)
        d = p - self._p0[root][None]
        dist = np.sum(nk * d, axis=2) - par[:, root, 2] - sep[None]
        return sign[None] * dist - self.robot.tool.ball_radius

    def jacobian(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Residuals (N,) m and their analytic Jacobian (N, P) w.r.t. the full vector."""
        kin = x[:N_KIN]
        p, j_kin, j_q = stylus_jacobian(kin, self.link_q(x), self.samples.reading)
        n, dn = self.face_normals(x)
        root = self.faces.root
        nk = n[root]
        p0, offset, sign = self._point_terms(x)
        d = p - p0
        r = sign * (np.sum(nk * d, axis=1) - offset - self.faces.separation)
        r = r - self.robot.tool.ball_radius
        jac = np.zeros((p.shape[0], self.n_params))
        jac[:, :N_KIN] = sign[:, None] * np.einsum("ni,nij->nj", nk, j_kin)
        if self.tau is not None:
            jac[:, self.i_comp: self.i_comp + N_JOINTS] = (
                sign[:, None] * np.einsum("ni,nij->nj", nk, j_q) * self.tau)
        rows = np.arange(p.shape[0])
        cols = N_KIN + 3 * root
        jac[rows, cols] = sign * np.einsum("ni,ni->n", dn[root, 0], d)
        jac[rows, cols + 1] = sign * np.einsum("ni,ni->n", dn[root, 1], d)
        jac[rows, cols + 2] = -sign
        return r, jac

    def constraint_residuals(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Perpendicularity pseudo-residuals (K,) already divided by SIGMA_PERPENDICULAR,
        and their Jacobian (K, P)."""
        k = len(self.gauge.perpendicular)
        res = np.zeros(k)
        jac = np.zeros((k, self.n_params))
        if k == 0:
            return res, jac
        n, dn = self.face_normals(x)
        pos = {self.gauge.faces[i].id: j for j, i in enumerate(self.roots)}
        tie = {p.b: p.a for p in self.gauge.parallel}
        for row, c in enumerate(self.gauge.perpendicular):
            ra, rb = pos[tie.get(c.a, c.a)], pos[tie.get(c.b, c.b)]
            # sign of a tied face does not matter for a zero dot product
            res[row] = float(n[ra] @ n[rb]) / SIGMA_PERPENDICULAR
            for j in range(2):
                jac[row, N_KIN + 3 * ra + j] += float(dn[ra, j] @ n[rb]) / SIGMA_PERPENDICULAR
                jac[row, N_KIN + 3 * rb + j] += float(n[ra] @ dn[rb, j]) / SIGMA_PERPENDICULAR
        return res, jac

    def constraint_residuals_many(self, xs: FloatArray) -> FloatArray:
        """Perpendicularity pseudo-residuals (K, n_perpendicular) of K full vectors xs
        (K, P) at once (as :meth:`constraint_residuals`, without the Jacobian)."""
        k = xs.shape[0]
        par = xs[:, N_KIN: self.i_comp].reshape(k, len(self.roots), 3)
        m = self._n0[None] + par[:, :, :1] * self._u[None] + par[:, :, 1:2] * self._v[None]
        n = m / np.linalg.norm(m, axis=2, keepdims=True)             # (K, F, 3)
        pos = {self.gauge.faces[i].id: j for j, i in enumerate(self.roots)}
        tie = {p.b: p.a for p in self.gauge.parallel}
        ra = np.array([pos[tie.get(c.a, c.a)] for c in self.gauge.perpendicular], dtype=int)
        rb = np.array([pos[tie.get(c.b, c.b)] for c in self.gauge.perpendicular], dtype=int)
        return np.sum(n[:, ra] * n[:, rb], axis=2) / SIGMA_PERPENDICULAR

    def robot_at(self, x: FloatArray, cov: FloatArray | None = None) -> Robot:
        """The robot with the kinematic part of x (and its compliances c1..c6, with their
        posterior standard deviations from ``cov`` (P, P) SI where given)."""
        robot = self.robot.with_kin_vector(x[:N_KIN])
        comp = robot.compliance
        if self.tau is None or comp is None:
            return robot
        sl = slice(self.i_comp, self.i_comp + N_JOINTS)
        std = (None if cov is None else
               np.where(self.space.free[sl], np.sqrt(np.clip(np.diag(cov)[sl], 0, None)), 0.0))
        return replace(robot, compliance=replace(comp, c=np.array(x[sl], dtype=float),
                                                 std=std))

    def stylus_points(self, x: FloatArray) -> FloatArray:
        """Stylus-ball centres (N, 3) m of this problem's touches under x."""
        return stylus(x[:N_KIN], self.link_q(x), self.samples.reading)
