"""Optimal design of a touch program: which touches to make, chosen on the NOMINAL model.

1. :func:`candidate_touches`: a large feasible set — touch points spread over every
   face, tool tilt up to ``tilt_max`` with random azimuth and wrist spin, IK on the
   nominal model within the joint limits (:func:`calib.targets.draw_touch_targets`,
   :func:`calib.ik.solve_touch_ik`).
   Feasibility beyond that (stand-off, collisions) is the caller's filter.
2. :func:`greedy_design`: picks touches one at a time from the candidates, each time
   the one that most improves the criterion, with rank-one updates of the posterior
   covariance (prior included, so the first picks are well defined):

   - ``"aligned"`` (default): the predicted RMS 3-D stylus error, after the best rigid
     alignment, over evaluation poses (default: all candidates) — the figure the
     true-accuracy check of a calibration reports (I-optimality);
   - ``"D"``: the log-determinant of the information (D-optimality; O1 grows with it).

3. :func:`check_program`: the identifiability and predicted accuracy of a program,
   printed before the first motion.

Units: SI inside (m, rad); the check's figures are in mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.errors import ProblemError
from calib.gauge import Gauge
from calib.identifiability import Identifiability, analyse, compliance_warnings, consistent
from calib.ik import solve_touch_ik, touch_configurations
from calib.kinematics import FloatArray
from calib.objective import MapObjective, spd_inverse
from calib.problem import Problem
from calib.robot import Robot
from calib.samples import Samples
from calib.targets import TargetError, draw_touch_targets

CRITERIA = ("aligned", "D")
FACE_MARGIN = 0.01
"""How far (m) inside a face's edges :func:`candidate_touches` draws its touch points; a
face smaller than 4 of these across is small and uses ``small_face_margin``."""


@dataclass(frozen=True)
class Candidates:
    """Candidate touches: face ids (C,), joint angles (C, 6) rad, planned readings (C,) m."""

    face: np.ndarray
    q: FloatArray
    reading: FloatArray

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def subset(self, idx: np.ndarray) -> Candidates:
        return Candidates(self.face[idx], self.q[idx], self.reading[idx])

    def samples(self) -> Samples:
        """As (planned) samples, for a Problem."""
        n = len(self)
        return Samples(sample_id=np.array([f"c{i:05d}" for i in range(n)]),
                       face=np.asarray(self.face, dtype=str), q=self.q,
                       reading=np.asarray(self.reading, dtype=float))


def candidate_touches(nominal: Robot, gauge: Gauge, per_face: int, rng: np.random.Generator,
                      *, tilt_max: float = float(np.radians(40)), margin: float = FACE_MARGIN,
                      small_face_margin: float = 0.003,
                      preload: tuple[float, float] = (0.0, 0.0),
                      faces: list[str] | None = None, configurations: int = 1
                      ) -> Candidates:
    """Up to ``per_face`` reachable touch targets per face (fewer where IK fails); a face
    smaller than 4 margins uses ``small_face_margin`` (a gauge block's top). With
    ``configurations`` k > 1 each target is a candidate in each of up to k different
    arm configurations (elbow and wrist variants, :func:`calib.ik.touch_configurations`):
    the same point, touched with other joint angles, hence other lever arms for every
    parameter."""
    if configurations < 1:
        raise TargetError(f"candidate touches: expected configurations >= 1, got "
                          f"{configurations}")
    faces = faces or list(gauge.ids)
    drawn = []
    for fid in faces:
        face = gauge.faces[gauge.index(fid)]
        small = face.size is not None and float(np.min(face.size)) < 4 * margin
        drawn.append(draw_touch_targets(nominal, gauge, fid, 3 * per_face, rng, tilt_max,
                                        preload=preload,
                                        margin=small_face_margin if small else margin))
    # one IK batch over every face; then per face the first ``per_face`` reached
    target = np.concatenate([d[0] for d in drawn])
    seeds = np.concatenate([d[2] for d in drawn], axis=1)
    if configurations > 1:
        q_k, have = touch_configurations(nominal, target, seeds, configurations)
    else:
        q_all, reach = solve_touch_ik(nominal, target, seeds)
        q_k, have = q_all[:, None], reach[:, None]
    fs, qs = [], []
    for k, fid in enumerate(faces):
        rows = slice(3 * per_face * k, 3 * per_face * (k + 1))
        first = np.flatnonzero(have[rows, 0])[:per_face]
        q = q_k[rows][first][have[rows][first]]                    # target-major order
        fs.append(np.full(q.shape[0], fid))
        qs.append(q)
    face_ids = np.concatenate(fs)
    return Candidates(face_ids, np.concatenate(qs).reshape(-1, 6),
                      np.full(face_ids.shape[0], 0.5 * (preload[0] + preload[1])))


@dataclass
class Design:
    """The chosen candidate indices, in pick order, and the criterion after each pick."""

    picks: list[int]
    criterion: str
    history: list[float] = field(default_factory=list)
    unit: str = ""


def greedy_design(problem: Problem, candidates: Candidates, n: int, *,
                  criterion: str = "aligned", eval_q: FloatArray | None = None,
                  eval_reading: FloatArray | None = None,
                  required: list[int] | None = None, exchange: int = 400,
                  weight: FloatArray | None = None) -> Design:
    """Pick ``n`` candidates greedily (a candidate at most once).

    ``problem`` gives the parameter space, prior, noise and constraint rows (its own
    samples are ignored). The 'aligned' criterion is evaluated at ``eval_q`` (E, 6) rad
    with ``eval_reading`` (E,) m: default the candidates with their planned readings;
    ``eval_q`` alone is evaluated at reading 0 (as the workspace figures are).
    ``required`` candidates are taken first. History: for
    'aligned' the predicted aligned RMS error over the evaluation poses (mm), for 'D'
    the log-determinant of the posterior information per prior sigma. The 'aligned'
    design starts from the D-optimal greedy and improves it by up to ``exchange`` swaps.
    ``weight`` (C,): each candidate's information relative to the problem's noise (a
    contact of fewer stops than the others carries less).
    """
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got '{criterion}'")
    cand = problem.with_samples(candidates.samples())
    x0 = problem.space.nominal
    obj = MapObjective(consistent(cand, x0))                 # all free coordinates
    j, jc = obj.rows(x0)                                      # (C, n), (K, n) per sigma
    if weight is not None:
        j = j * np.sqrt(np.asarray(weight, dtype=float))[:, None]
    n_c = len(candidates)
    p = spd_inverse(np.eye(j.shape[1]) + jc.T @ jc, "design: prior and constraint rows")
    if criterion == "aligned":
        eq = candidates.q if eval_q is None else np.asarray(eval_q, dtype=float)
        er = _eval_readings(candidates, eval_q, eval_reading)
        g = obj.stylus_rows(eq, er)
        a = g.T @ g / eq.shape[0]                             # mean square per unit P
    taken = np.zeros(n_c, dtype=bool)
    design = Design([], criterion, unit="mm" if criterion == "aligned" else "")

    def take(k: int) -> None:
        nonlocal p
        pj = p @ j[k]
        p = p - np.outer(pj, pj) / (1.0 + j[k] @ pj)
        taken[k] = True
        design.picks.append(int(k))
        if criterion == "aligned":
            design.history.append(float(np.sqrt(max(np.sum(a * p), 0.0)) * 1e3))
        else:
            design.history.append(float(-np.linalg.slogdet(p)[1]))

    for k in required or []:
        take(k)
    # greedy on D first: it spreads the touches over every direction (a greedy on the
    # aligned error alone is myopic: on the reference gauge it put 77 of 80 touches on
    # one face, predicting 0.074 mm against 0.009 mm for 80 random ones)
    while len(design.picks) < min(n, n_c):
        pj = j @ p                                            # (C, n)
        gain = np.log(1.0 + np.sum(pj * j, axis=1))           # increase of log det
        gain[taken] = -np.inf
        take(int(np.argmax(gain)))
    if criterion == "aligned":
        p = _exchange(j, p, a, taken, design, fixed=len(required or []), rounds=exchange)
        design.history.append(float(np.sqrt(max(np.sum(a * p), 0.0)) * 1e3))
    return design


def _eval_readings(candidates: Candidates, eval_q: FloatArray | None,
                   eval_reading: FloatArray | None) -> FloatArray:
    """Readings (E,) m of the evaluation poses: given, the candidates' own when the poses
    are the candidates, else 0 (the stylus at the indicator's zero, as the workspace
    figures take it)."""
    e = len(candidates) if eval_q is None else np.asarray(eval_q).shape[0]
    if eval_reading is None:
        return candidates.reading if eval_q is None else np.zeros(e)
    er = np.asarray(eval_reading, dtype=float)
    if er.shape != (e,):
        raise ProblemError(f"eval_reading has shape {er.shape}, expected ({e},): one "
                           "reading per evaluation pose")
    return er


def _exchange(j: FloatArray, p: FloatArray, a: FloatArray, taken: np.ndarray, design: Design,
              fixed: int, rounds: int) -> FloatArray:
    """Fedorov-style exchange on trace(A P): swap the design point whose removal costs
    least for the candidate whose addition gains most, while that lowers the criterion.
    Rank-one down- and up-dates of P; ``design.picks`` is edited in place."""
    for _ in range(rounds):
        picks = np.array(design.picks[fixed:], dtype=int)
        if picks.size == 0:
            break
        pj = j[picks] @ p
        lev = np.sum(pj * j[picks], axis=1)
        loss = np.sum((pj @ a) * pj, axis=1) / np.maximum(1.0 - lev, 1e-12)
        out = int(np.argmin(loss))
        k_out = int(picks[out])
        v = pj[out]
        p_minus = p + np.outer(v, v) / max(1.0 - lev[out], 1e-12)
        qj = j @ p_minus
        gain = np.sum((qj @ a) * qj, axis=1) / (1.0 + np.sum(qj * j, axis=1))
        gain[taken] = -np.inf
        k_in = int(np.argmax(gain))
        if not gain[k_in] > loss[out] * (1.0 + 1e-9):
            break
        w = qj[k_in]
        p = p_minus - np.outer(w, w) / (1.0 + w @ j[k_in])
        taken[k_out], taken[k_in] = False, True
        design.picks[fixed + out] = k_in
    return p


@dataclass(frozen=True)
class ProgramCheck:
    """What a program can identify and how well, before any motion."""

    ident: Identifiability
    predicted_aligned_mm: float
    predicted_raw_mm: float
    noise_mm: float
    n_touches: int
    missing: tuple[str, ...]
    #: predicted aligned RMS error (mm) over the evaluation poses given (the accuracy
    #: workspace), None without them
    predicted_workspace_mm: float | None = None
    #: how well the touches determine each estimated joint compliance, in words
    #: (:func:`calib.identifiability.compliance_warnings`)
    compliance: tuple[str, ...] = ()

    def lines(self) -> list[str]:
        """Human-readable summary (units in the text)."""
        out = [f"program: {self.n_touches} touches; {self.ident.rank} of "
               f"{len(self.ident.names)} estimated parameters identifiable "
               f"(condition {self.ident.condition_number:.3g})"]
        if self.ident.combinations:
            out.append("not identifiable (held at the prior): "
                       + "; ".join(self.ident.combinations))
        out.append(f"predicted 3-D error at the touch poses after calibration: "
                   f"{self.predicted_aligned_mm:.4f} mm RMS after the best rigid alignment "
                   f"(noise {self.noise_mm * 1e3:.1f} um per touch; geometric errors only)")
        if self.predicted_workspace_mm is not None:
            out.append(f"predicted 3-D error over the accuracy workspace after calibration: "
                       f"{self.predicted_workspace_mm:.4f} mm RMS after the best rigid "
                       "alignment (geometric errors only)")
        out.extend(self.compliance)
        if self.missing:
            out.append("LOST compared with the whole candidate set: " + "; ".join(self.missing))
        return out


def check_program(problem: Problem, samples: Samples, reference: Identifiability | None = None,
                  eval_q: FloatArray | None = None) -> ProgramCheck:
    """Identifiability of ``samples`` (planned touches) in ``problem``'s space and the
    predicted error of the fit at those poses, and with ``eval_q`` (E, 6) rad at those
    poses (reading 0: the accuracy workspace, what the 'aligned' design minimises).
    ``reference`` (e.g. the analysis of the whole candidate set) names what the program
    loses against it."""
    prob = problem.with_samples(samples)
    x0 = prob.space.nominal
    ident = analyse(prob, x0)
    obj = MapObjective(consistent(prob, x0))                 # all free coordinates
    cov, _ = obj.posterior(x0)
    e = samples.q.shape[0]
    pred = obj.predicted_error(cov, samples.q, samples.reading)
    aligned, raw = pred["aligned_rms_mm"], pred["raw_rms_mm"]
    ws = None if eval_q is None else obj.predicted_error(cov, eval_q)["aligned_rms_mm"]
    missing: tuple[str, ...] = ()
    if reference is not None and e < reference.rank:
        missing = (f"{e} touches cannot identify the {reference.rank} parameters the gauge "
                   f"can (plan {2 * reference.rank} or more)",)
    elif reference is not None and ident.rank < reference.rank:
        ref = set(reference.combinations)
        missing = tuple(c for c in ident.combinations if c not in ref) or (
            f"rank {ident.rank} < {reference.rank}",)
    return ProgramCheck(ident, aligned, raw, problem.noise * 1e3, e, missing, ws,
                        tuple(compliance_warnings(prob, ident)))
