"""Which parameters the touches can identify, and which combinations they cannot.

Method (NOTES.md). The weighted Jacobian of the residuals (and of the stiff constraint
rows) with respect to the estimated parameters is evaluated with *consistent* readings:
each reading is replaced by the one that makes the model's residual exactly zero, so
the analysis is a property of the poses and the gauge, not of the current misfit (at a
point with millimetre residuals the scale symmetry, for one, is only approximate).
Columns are scaled to unit norm; SVD and QR with column pivoting rank it by a RELATIVE
tolerance (``s_i / s_1``, ``|R_ii| / |R_11|``). The SVD null space is then named:
first against the symmetries a co-estimated fixture cannot break (overall scale; a
rotation about, and a translation along, the base z axis together with the faces),
then the rest by its dominant parameters (e.g. ``d6 - tool_length``).

The identifiable basis (the subspace coordinates every estimator searches in) is a
function of the identifiable subspace alone, not of the SVD that found it: see
:func:`subspace_bases`.

Observability indices of the retained singular values ``s_1 >= ... >= s_L`` of the
column-scaled Jacobian over ``m`` touches: O1 = (s_1...s_L)^(1/L) / sqrt(m) (Borm & Menq),
O2 = s_L / s_1, O3 = s_L, O4 = s_L^2 / s_1 (Nahvi & Hollerbach).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from calib.errors import DataError
from calib.kinematics import (
    I_TOOL,
    KIN_IS_LENGTH,
    N_JOINTS,
    N_KIN,
    FloatArray,
    flange,
    kin_index,
)
from calib.objective import MapObjective
from calib.problem import Problem

DEFAULT_RTOL = 1e-6
#: A candidate direction counts as unidentifiable when this much of it lies in the null space.
IN_NULL = 0.999


@dataclass(frozen=True)
class Identifiability:
    """Result of :func:`analyse`.

    Attributes:
        names: estimated parameter names, in the problem's order.
        singular_values: (n,) of the column-scaled Jacobian, descending.
        rank: number of identifiable directions.
        rtol: relative tolerance used.
        base_parameters: names of a maximal identifiable subset: the kept axes of the
            basis, in parameter order (a function of the subspace alone).
        dependent: names of the estimated parameters outside that subset.
        null_basis: (n, k) orthonormal basis (prior-scaled coordinates z) of the
            unidentifiable directions.
        basis: (n, rank) orthonormal basis (z coordinates) of the identifiable ones:
            column i is the unit vector of the identifiable subspace closest to the axis
            of parameter ``basis_axes[i]`` (see :func:`subspace_bases`).
        basis_axes: (rank,) the free parameters whose axes the basis columns follow,
            in parameter order.
        combinations: plain-words names of the unidentifiable directions.
        condition_number: s_1 / s_L of the identifiable part (column-scaled).
        observability: {'O1'..'O4'}.
        n_touches: number of touches analysed.
    """

    names: tuple[str, ...]
    singular_values: FloatArray
    rank: int
    rtol: float
    base_parameters: tuple[str, ...]
    dependent: tuple[str, ...]
    null_basis: FloatArray
    basis: FloatArray
    basis_axes: tuple[str, ...]
    combinations: tuple[str, ...]
    condition_number: float
    observability: dict[str, float]
    n_touches: int

    def unidentifiable(self, label: str) -> bool:
        """True if a named combination starts with ``label`` (e.g. 'scale', 'theta1')."""
        return any(c.startswith(label) for c in self.combinations)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary."""
        return {
            "n_estimated": len(self.names),
            "rank": self.rank,
            "rtol": self.rtol,
            "identifiable_set": list(self.base_parameters),
            "dependent_parameters": list(self.dependent),
            "unidentifiable_combinations": list(self.combinations),
            "condition_number": self.condition_number,
            "observability": self.observability,
            "n_touches": self.n_touches,
            "singular_values_relative": [float(s) for s in
                                         self.singular_values / self.singular_values[0]],
        }


SLOPE_MIN = 1e-9
"""Below this ``|d residual / d reading|`` (m/m: ``(1 + g) |n . z_tool|``) the tool axis
lies in the face: no reading moves the ball onto it."""


def consistent(problem: Problem, x: FloatArray) -> Problem:
    """A copy of ``problem`` whose readings make every residual under ``x`` exactly zero.

    Raises DataError naming the touches whose tool axis lies in their face under ``x``
    (``|d r / d reading|`` below :data:`SLOPE_MIN`): no reading zeroes their residual, and
    keeping them would leave the analysis at an inconsistent point without a word."""
    s = problem.samples
    r = problem.residuals(x)
    t = flange(x[:N_KIN], problem.link_q(x))
    n, _ = problem.face_normals(x)
    nk = n[problem.faces.root] * problem.faces.sign[:, None]
    # residual is linear in the reading: d r / d reading = -(1 + g) n . z6
    slope = -(1.0 + x[I_TOOL + 3]) * np.sum(nk * t[:, :3, 2], axis=1)
    flat = np.abs(slope) <= SLOPE_MIN
    if np.any(flat):
        ids = [str(i) for i in s.sample_id[flat]]
        more = f" (and {len(ids) - 10} more)" if len(ids) > 10 else ""
        raise DataError(
            f"touch {', '.join(ids[:10])}{more}: the tool axis lies in the touched face "
            f"(|n . z_tool| <= {SLOPE_MIN:g}), so no reading puts the ball on it; "
            "a touch needs the plunger to move against the face")
    return problem.with_samples(replace(s, reading=s.reading - r / slope))


def symmetry_directions(problem: Problem, x: FloatArray) -> dict[str, FloatArray]:
    """Physical directions (P,) along which a co-estimated fixture may move with the robot.

    'scale': every length, face offset and the indicator gain grow in proportion;
    'theta1': the robot and the faces rotate together about base z;
    'd1': the robot and the faces translate together along base z.
    """
    p = problem.n_params
    out: dict[str, FloatArray] = {}
    n, dn = problem.face_normals(x)
    faces = [problem.gauge.faces[i] for i in problem.roots]
    scale = np.zeros(p)
    scale[:N_KIN] = np.where(KIN_IS_LENGTH, x[:N_KIN], 0.0)
    scale[I_TOOL + 3] = 1.0 + x[I_TOOL + 3]
    rot = np.zeros(p)
    rot[kin_index("theta", 1)] = 1.0
    trans = np.zeros(p)
    trans[kin_index("d", 1)] = 1.0
    z = np.array([0.0, 0.0, 1.0])
    rb = problem.robot.tool.ball_radius
    for k, f in enumerate(faces):
        base = N_KIN + 3 * k
        delta = x[base + 2]
        scale[base + 2] = delta + rb + float(n[k] @ f.point)
        tilt = np.linalg.lstsq(dn[k].T, np.cross(z, n[k]), rcond=None)[0]
        rot[base: base + 2] = tilt
        rot[base + 2] = float(n[k] @ np.cross(z, f.point + delta * n[k]))
        trans[base + 2] = float(n[k] @ z)
    out["scale"] = scale
    out["theta1"] = rot
    out["d1"] = trans
    return out


_SYMMETRY_WORDS = {
    "scale": "scale (all lengths, face offsets and the indicator gain together)",
    "theta1": "theta1 + fixture rotation about base z",
    "d1": "d1 + fixture translation along base z",
}


def _canonical_order(vec: FloatArray) -> list[int]:
    """Component indices by decreasing magnitude; magnitudes equal to 6 digits (relative to
    the largest) are tied and go in parameter order, so rounding noise between runs cannot
    reorder (or flip the sign of) ``a6 - tool_x``."""
    top = float(np.abs(vec).max()) or 1.0
    rel = np.round(np.abs(vec) / top, 6)
    return sorted(range(vec.shape[0]), key=lambda i: (-rel[i], i))


def canonical_sign(basis: FloatArray) -> FloatArray:
    """Columns of ``basis`` (n, k), each flipped so that its largest-magnitude component
    (ties broken by parameter order) is positive."""
    out = np.array(basis, dtype=float, copy=True)
    for j in range(out.shape[1]):
        if out.shape[0] and out[_canonical_order(out[:, j])[0], j] < 0:
            out[:, j] = -out[:, j]
    return out


def _name_combination(vec: FloatArray, names: tuple[str, ...]) -> str:
    big = np.abs(vec) >= 0.1 * np.abs(vec).max()
    order = _canonical_order(vec)
    lead = vec[order[0]]
    terms = []
    for i in order:
        if not big[i]:
            continue
        c = vec[i] / lead
        sign = "-" if c < 0 else "+"
        mag = abs(c)
        coef = "" if abs(mag - 1) < 0.05 else f"{mag:.2f}*"
        terms.append(f"{sign} {coef}{names[i]}")
    text = " ".join(terms)
    return text[2:] if text.startswith("+ ") else text


def analyse(problem: Problem, x: FloatArray | None = None,
            rtol: float = DEFAULT_RTOL) -> Identifiability:
    """Identifiability of the estimated parameters from the problem's touches at ``x``
    (default: nominal): the weighted Jacobian of the
    :class:`~calib.objective.MapObjective` at consistent readings, column-scaled, ranked
    by SVD (null space); the maximal identifiable subset is the basis' kept axes."""
    x = problem.space.nominal if x is None else x
    cons = consistent(problem, x)
    names = problem.space.free_names
    js, scale, zero_cols = _column_scaled(MapObjective(cons).weighted_jacobian(x))
    s, null_z = _null_space(js, scale, zero_cols, rtol)
    basis, null_basis, axes = subspace_bases(null_z)
    rank = basis.shape[1]
    base = tuple(names[i] for i in sorted(axes))
    kept = s[:rank]
    if rank:
        o1 = float(np.exp(np.mean(np.log(kept))) / np.sqrt(max(cons.samples.q.shape[0], 1)))
        obs = {"O1": o1, "O2": float(kept[-1] / kept[0]), "O3": float(kept[-1]),
               "O4": float(kept[-1] ** 2 / kept[0])}
        cond = float(kept[0] / kept[-1])
    else:
        obs = {"O1": 0.0, "O2": 0.0, "O3": 0.0, "O4": 0.0}
        cond = float("inf")
    return Identifiability(
        names=names, singular_values=s, rank=rank, rtol=rtol, base_parameters=base,
        dependent=tuple(nm for nm in names if nm not in base), null_basis=null_basis,
        basis=basis, basis_axes=tuple(names[i] for i in axes),
        combinations=_name_null_space(problem, x, null_basis),
        condition_number=cond, observability=obs, n_touches=len(problem.samples),
    )


def _column_scaled(jw: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Columns of jw (m, n) scaled to unit norm: the scaled matrix, the scale (n,) and
    the columns that are zero but for rounding (e.g. theta1 on a horizontal face)."""
    norms = np.linalg.norm(jw, axis=0)
    zero_cols = norms <= 1e-10 * (norms.max() if norms.size else 0.0)
    scale = np.where(zero_cols, 0.0, 1.0 / np.where(zero_cols, 1.0, norms))
    return jw * scale, scale, zero_cols


def _null_space(js: FloatArray, scale: FloatArray, zero_cols: NDArray[np.bool_],
                rtol: float) -> tuple[FloatArray, FloatArray]:
    """Singular values (n,) of the column-scaled js and an orthonormal basis (n, k) of
    its null space in z coordinates (per prior sigma), in whatever rotation the SVD
    gives (:func:`subspace_bases` makes the bases the estimators use)."""
    n = js.shape[1]
    if js.shape[0] == 0:
        s, vt = np.zeros(n), np.eye(n)
    else:
        _, s, vt = np.linalg.svd(js, full_matrices=True)
        s = np.concatenate([s, np.zeros(n - s.shape[0])]) if s.shape[0] < n else s
    s1 = s[0] if s.size and s[0] > 0 else 1.0
    rank = int(np.sum(s > rtol * s1))
    # null vectors in column-scaled coordinates -> z coordinates (per prior sigma)
    null_z = vt[rank:].T * scale[:, None]
    if np.any(zero_cols):
        null_z[zero_cols] = 0.0
        null_z = np.hstack([null_z, np.eye(n)[:, zero_cols]])
    return s, _orthonormal(null_z)


TIE_RTOL = 1e-6
"""Null-space weights of two parameter axes within this fraction of each other are tied
(e.g. ``d6`` and ``tool_length``, exactly 1/sqrt(2) each in ``d6 - tool_length``): the
tie goes by parameter order, not by the rounding noise that separates them."""


def subspace_bases(null_z: FloatArray) -> tuple[FloatArray, FloatArray, list[int]]:
    """Canonical orthonormal bases of the identifiable subspace and of the null space, from
    any orthonormal basis ``null_z`` (n, k) of the null space (z coordinates).

    Returns ``(basis (n, n-k), null_basis (n, k), kept)``; ``kept`` (n-k,) are the
    parameter indices, ascending, whose axes the basis columns follow.

    Why: the SVD determines the identifiable subspace, but the orthonormal basis it
    returns of it is any rotation within it (all its vectors have singular value 1 in
    the projector ``I - N N^T``), so noise at the 1e-16 level in the Jacobian, or the
    order of the touches, rotated the basis, and with it the +-4 sigma box of SA, PSO
    and DE, the cubature points of the SCKF and the ``at_bound`` names. Everything here
    is a function of the projector ``P = I - N N^T`` alone (unique for the subspace,
    continuous in the Jacobian while the rank holds):

    1. Axes to drop (k of them, the dependent parameters): greedily the parameter axis
       that lies most in the null space (largest row norm of N), deflated after each
       pick (a column-pivoted QR of ``N^T``, which depends on N only through
       ``N N^T``); ties within :data:`TIE_RTOL` drop the later parameter. Greedy
       maximises ``|det N_dropped|``, which is ``|det|`` of the kept columns' block
       of any basis, so the kept axes are as independent in the subspace as they get.
    2. ``basis`` = the polar factor of ``P E`` (E: the kept axes), i.e.
       ``P E (E^T P E)^(-1/2)``: among all orthonormal bases of the subspace, the one
       closest (Frobenius) to the kept parameter axes (orthogonal Procrustes), so each
       identifiable coordinate w_i is as nearly one parameter's prior-scaled deviation
       as the subspace allows and the box ``|w_i| <= 4`` is as near a per-parameter
       +-4 prior-sigma box as it can be. Its sign is fixed by construction:
       ``basis^T E = (E^T P E)^(1/2)`` is positive definite, so each column's component
       along its own axis is positive.
    3. ``null_basis`` likewise: the polar factor of ``(I - P) D`` (D: the dropped axes),
       signs by :func:`canonical_sign`.
    """
    n, k = null_z.shape
    resid = np.array(null_z, dtype=float, copy=True)
    dropped: list[int] = []
    for _ in range(k):
        norms = np.linalg.norm(resid, axis=1)
        norms[dropped] = -1.0
        top = float(norms.max())
        j = int(np.flatnonzero(norms >= top * (1.0 - TIE_RTOL))[-1])
        dropped.append(j)
        u = resid[j] / top
        resid -= np.outer(resid @ u, u)
    kept = [i for i in range(n) if i not in dropped]
    null_proj = null_z @ null_z.T
    proj = np.eye(n) - null_proj
    basis = (scipy.linalg.polar(proj[:, kept])[0] if kept else np.zeros((n, 0)))
    null_basis = (canonical_sign(scipy.linalg.polar(null_proj[:, sorted(dropped)])[0])
                  if dropped else np.zeros((n, 0)))
    return basis, null_basis, kept


def _name_null_space(problem: Problem, x: FloatArray, null_basis: FloatArray
                     ) -> tuple[str, ...]:
    """Plain-words names of the null directions: the fixture symmetries first, then
    the rest by its dominant parameters (a sparse basis of what is left)."""
    names = problem.space.free_names
    combos: list[str] = []
    matched: list[FloatArray] = []
    idx = problem.space.free_index
    for key, direction in symmetry_directions(problem, x).items():
        held = np.delete(direction, idx)
        if null_basis.shape[1] == 0 or np.any(
            np.abs(held) > 1e-12 * max(1.0, np.abs(direction).max())
        ):
            continue
        dz = direction[idx] / problem.space.sigma[idx]
        if not np.any(dz):
            continue
        dz = dz / np.linalg.norm(dz)
        if np.linalg.norm(null_basis.T @ dz) > IN_NULL:
            combos.append(_SYMMETRY_WORDS[key])
            matched.append(dz)
    remaining = null_basis
    if matched:
        sym = _orthonormal(np.stack(matched, axis=1))
        remaining = _orthonormal(null_basis - sym @ (sym.T @ null_basis),
                                 drop=sym.shape[1])
    if remaining.shape[1]:
        # a sparse basis of what is left: pivot rows of the null space
        _, _, piv = scipy.linalg.qr(remaining.T, pivoting=True)
        lead = piv[: remaining.shape[1]]
        coeffs = np.linalg.solve(remaining[lead].T, remaining.T).T  # (n, k), identity on lead
        # in parameter order of each combination's leading term, whatever the pivots were
        vecs = sorted((coeffs[:, j] for j in range(coeffs.shape[1])),
                      key=lambda v: _canonical_order(v)[0])
        combos.extend(_name_combination(v, names) for v in vecs)
    return tuple(combos)


def _orthonormal(a: FloatArray, drop: int = 0) -> FloatArray:
    """Orthonormal basis of the column space of a (n, k); ``drop`` smallest removed."""
    if a.shape[1] == 0:
        return a
    u, s, _ = np.linalg.svd(a, full_matrices=False)
    keep = int(np.sum(s > 1e-9 * max(s[0], 1e-300)))
    keep = min(keep, a.shape[1] - drop)
    return u[:, :keep]


def warnings_for(problem: Problem, ident: Identifiability) -> list[str]:
    """Plain-words warnings about what the gauge set-up cannot identify."""
    out: list[str] = []
    n_faces = len({str(f) for f in problem.samples.face})
    if ident.unidentifiable("scale"):
        if n_faces == 1:
            out.append(
                "one face only: scale, theta1 and d1 are not identifiable — add a second face "
                "or a gauge block of known length"
            )
        else:
            out.append(
                "scale is not identifiable: no touched pair of parallel faces with a known "
                "separation — touch both faces of a gauge block of known length"
            )
    elif n_faces == 1:
        out.append("one face only: in-plane errors are poorly observed — add faces with "
                   "other normals")
    if ident.unidentifiable("theta1") or ident.unidentifiable("d1"):
        out.append(
            "theta1 and d1 trade against the co-estimated fixture's pose: the base frame "
            "cannot be pinned (3-D accuracy is judged after a rigid alignment)"
        )
    out.extend(compliance_warnings(problem, ident))
    return out


COMPLIANCE_LOOSE = 0.1
"""An estimated c_i whose posterior sigma (nominal model, the check's noise) is above
this share of its prior sigma, and at most :data:`COMPLIANCE_WEAK`, is named with how
well the touches determine it (the twin's default program: c3 at 13 %, c2 below 10 %)."""
COMPLIANCE_WEAK = 0.5
"""A joint compliance whose posterior sigma (at nominal, the problem's noise) is above
this share of its prior sigma is named as poorly separated by the touches."""


def compliance_warnings(problem: Problem, ident: Identifiability) -> list[str]:
    """Plain words for each estimated joint compliance c_i the touches cannot separate
    (issue 12 item 5): a zero gravity torque (a vertical axis), or a torque that varies
    so little over the touches that c_i trades with the geometry (named: the parameter
    most correlated with it in the posterior), with what to add."""
    tau = problem.tau
    if tau is None or not any(n.startswith("c") and n[1:].isdigit()
                              for n in problem.space.free_names):
        return []
    sp = problem.space
    x = sp.nominal
    cons = consistent(problem, x)
    cov, _ = MapObjective(cons, ident).posterior(x)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    idx = sp.free_index
    out: list[str] = []
    for j in range(N_JOINTS):
        i = problem.i_comp + j
        if not sp.free[i]:
            continue
        name, t = sp.names[i], tau[:, j]
        span = float(np.ptp(t)) if t.size else 0.0
        if not t.size or np.abs(t).max() <= 1e-9 * max(np.abs(tau).max(), 1.0):
            out.append(f"{name}: the gravity torque about joint {j + 1} is zero at every "
                       f"touch (a vertical axis), so {name} is not identifiable: hold it "
                       "(estimate: false in the robot file)")
            continue
        share = sd[i] / sp.sigma[i]
        if COMPLIANCE_LOOSE < share <= COMPLIANCE_WEAK:
            out.append(
                f"{name} is determined only to +-{sd[i] * 1e6:.3g} urad/(N m) by these "
                f"touches (1 std, {share:.0%} of its prior sigma): the torque about joint "
                f"{j + 1} varies {span:.0f} N m over them (from {t.min():.0f} to "
                f"{t.max():.0f}); expect {name} within about that, not to a few per cent")
            continue
        if share <= COMPLIANCE_WEAK:
            continue
        others = [k for k in idx if k != i]
        corr = cov[i, others] / np.where(sd[others] > 0, sd[others] * sd[i], 1.0)
        k = others[int(np.argmax(np.abs(corr)))] if others else i
        trade = (f"; it trades with {sp.names[k]} (correlation {corr[others.index(k)]:+.2f})"
                 if others else "")
        out.append(
            f"{name} is poorly separated by these touches: posterior sigma "
            f"{share:.0%} of its prior; the torque about joint {j + 1} only varies "
            f"{span:.0f} N m (from {t.min():.0f} to {t.max():.0f}){trade}. Add poses "
            "that vary q2 and q3 more (the arm reaching low and high, elbow and wrist "
            "configurations), or the same point reached in other arm configurations")
    return out
