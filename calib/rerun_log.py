"""Rerun logging of fits (the only module of ``calib`` that imports rerun, lazily).

Entity paths written (timelines in brackets):

- ``fit/cost/<method>`` [iteration]: 0.5 |F|^2 per iteration, live through
  :class:`RerunObserver` (the paper's Fig. 4); ``fit/log10_cost/<method>`` likewise.
  ``sckf+lm`` is written ``sckf_lm`` (a '+' would need escaping).
- ``fit/metrics/<part>_<metric>`` (static): bar charts over the methods in the order
  of ``fit/metrics/methods`` (Fig. 3); ``<part>`` is train, test or true_*.
- ``fit/residuals/<method>`` [touch]: signed held-out residuals in mm, touch by touch,
  with ``before`` for the nominal model (Fig. 5); ``fit/readings_mm`` [touch]: the
  held-out touches' readings.
- ``cell/gauge/<face>``, ``cell/gauge/solids`` (static): the fixture at the calibrated
  face planes (:func:`log_fixture`); ``cell/touches/training`` and
  ``cell/touches/held_out`` (static): every touch's stylus centre under the calibrated
  model, coloured by its |residual| (green 0 -> red at :data:`RESIDUAL_RED_SIGMA`
  noise sigmas, ``residual_mm`` beside); ``cell/robot/{links,arm,stylus}`` [touch]: the
  calibrated arm at each held-out touch (:func:`log_arm`).
- ``error_field/<before|after>/<calibrated|truth>`` (static): one arrow per workspace
  pose from the nominal model's stylus centre (reading 0) to the calibrated model's
  prediction or the physical truth, magnified :data:`ERROR_FIELD_MAGNIFY` times
  (:func:`log_error_field`; ``error_mm`` and ``magnify`` beside the arrows).

- validation.rrd (:func:`write_validation_rrd`, ``dialcal validate`` on the twin and so
  the main job): ``error_field/<before|after>/truth`` and ``.../truth_aligned`` from
  the nominal intent to the tracked physical stylus at the nominal and the compensated
  joint targets, ``validation/cube/{commanded,before,after}`` the ISO 9283 cube and
  ``validation/metrics/*`` the figures as bars (:func:`log_validation`), with its own
  blueprint (:func:`validation_blueprint`). A Rerun file sink cannot append, and
  calibration.rrd is closed before the validation runs: hence a file of its own.

The recording carries a blueprint (:func:`calibration_blueprint`, sent by
:func:`send_blueprint`): the viewer opens on the cell, the error field, the residual and
reading series, the cost curves and the metric bars. :func:`read_blueprint` reads the
views back from a file (``dialcal review`` lists them).

Open a file with ``rerun out/calibration.rrd`` (the viewer ships with rerun-sdk).
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from calib.clearance import fixture_boxes, link_segments
from calib.errors import DataError
from calib.gauge import Gauge
from calib.kinematics import FloatArray, chain, stylus
from calib.model import predict, quaternions
from calib.robot import Robot

if TYPE_CHECKING:
    from calib.problem import Problem
    from calib.validation import Program as ValidationProgram

PREFIX = "fit"
#: the 3-D cell of a calibration: fixture, touches, arm
CELL = "cell"
#: the error-field arrows (``error_field/<before|after>/<calibrated|truth>``)
ERROR_FIELD = "error_field"
#: the error-field arrows are this many times their true length (a 3 mm error in a
#: 1.6 m reach would not be seen); ``error_mm`` beside them holds the true lengths
ERROR_FIELD_MAGNIFY = 100.0
#: a touch is drawn red at this many noise sigmas of |residual| (green at 0)
RESIDUAL_RED_SIGMA = 3.0
#: the validation's entities (validation.rrd): the ISO cube and the metric bars
VALIDATION = "validation"
#: point colours of the ISO cube: commanded, attained at nominal / compensated targets
CUBE_COLOURS = {"commanded": (40, 180, 60), "before": (230, 140, 20),
                "after": (60, 120, 230)}
#: arrow colours: to the calibrated prediction, to the truth, a pose not compensated
ARROW_COLOURS = {"calibrated": (60, 120, 230), "truth": (230, 140, 20),
                 "failed": (220, 40, 40)}


def entity_name(label: str) -> str:
    """A method name as an entity-path part ('sckf+lm' -> 'sckf_lm': '+' needs escaping)."""
    return label.replace("+", "_")


def open_recording(path: str | Path, application_id: str = "dialcal") -> Any:
    """A rerun RecordingStream writing to the .rrd file ``path`` (no viewer needed)."""
    import rerun as rr

    rec = rr.RecordingStream(application_id)
    rec.set_sinks(rr.FileSink(str(path)))
    return rec


class RerunObserver:
    """An estimator observer that logs the cost of every iteration as it happens."""

    def __init__(self, rec: Any) -> None:
        self.rec = rec

    def __call__(self, method: str, iteration: int, cost: float, x: FloatArray) -> None:
        import rerun as rr

        self.rec.set_time("iteration", sequence=int(iteration))
        name = entity_name(method)
        self.rec.log(f"{PREFIX}/cost/{name}", rr.Scalars(float(cost)))
        self.rec.log(f"{PREFIX}/log10_cost/{name}",
                     rr.Scalars(float(np.log10(max(cost, 1e-300)))))


def log_metric_bars(rec: Any, methods: list[str], table: dict[str, dict[str, float]], *,
                    prefix: str = f"{PREFIX}/metrics") -> None:
    """Bar charts (static), one per metric at ``<prefix>/<metric>``: ``table[metric]
    [method]`` values, the bars in the order of ``methods`` (``<prefix>/methods`` says
    it)."""
    import rerun as rr

    rec.log(f"{prefix}/methods", rr.TextDocument("\n".join(
        f"{i}: {m}" for i, m in enumerate(methods))), static=True)
    for metric, values in table.items():
        bars = np.array([values.get(m, np.nan) for m in methods], dtype=float)
        rec.log(f"{prefix}/{metric}", rr.BarChart(bars), static=True)


def log_residuals(rec: Any, label: str, residuals_m: FloatArray) -> None:
    """Signed residuals (N,) m touch by touch on the 'touch' timeline, in mm."""
    import rerun as rr

    for k, r in enumerate(np.asarray(residuals_m) * 1e3):
        rec.set_time("touch", sequence=k)
        rec.log(f"{PREFIX}/residuals/{entity_name(label)}", rr.Scalars(float(r)))


def log_readings(rec: Any, readings_m: FloatArray) -> None:
    """Indicator readings (N,) m touch by touch on the 'touch' timeline, in mm."""
    import rerun as rr

    for k, r in enumerate(np.asarray(readings_m) * 1e3):
        rec.set_time("touch", sequence=k)
        rec.log(f"{PREFIX}/readings_mm", rr.Scalars(float(r)))


# --- the 3-D cell -------------------------------------------------------------------


def quat_xyzw(rot: FloatArray) -> FloatArray:
    """Quaternion (x, y, z, w) of a rotation matrix (3, 3) (Rerun's order): that of
    :func:`calib.model.quaternions` with the scalar moved last."""
    return np.roll(quaternions(rot)[0], -1)


def log_fixture(rec: Any, prefix: str, gauge: Gauge,
                planes: dict[str, tuple[FloatArray, float]] | None = None) -> None:
    """The fixture (static): ``<prefix>/<face>`` the face outlines, ``<prefix>/solids``
    the boxes the planner keeps clear of (:func:`calib.clearance.fixture_boxes`), at the
    nominal face planes or at ``planes`` (face -> (unit normal (3,), c m), n . x = c)."""
    import rerun as rr

    boxes = fixture_boxes(gauge, planes)
    for b in boxes:
        hu, hv, hn = b.half
        front = b.centre + hn * b.rot[:, 2]
        u, v = hu * b.rot[:, 0], hv * b.rot[:, 1]
        corners = np.array([front - u - v, front + u - v, front + u + v, front - u + v,
                            front - u - v])
        rec.log(f"{prefix}/{b.face}", rr.LineStrips3D([corners]), static=True)
    rec.log(f"{prefix}/solids", rr.Boxes3D(
        centers=[b.centre for b in boxes], half_sizes=[b.half for b in boxes],
        quaternions=[quat_xyzw(b.rot) for b in boxes], labels=[b.face for b in boxes],
        colors=[(150, 150, 170)]), static=True)


def capsules(a: FloatArray, b: FloatArray, r: FloatArray) -> Any:
    """Rerun capsules from segments a -> b (K, 3) m with radii (K,) m."""
    import rerun as rr
    from scipy.spatial.transform import Rotation

    d = b - a
    length = np.linalg.norm(d, axis=1)
    z = np.array([0.0, 0.0, 1.0])
    quats = [Rotation.align_vectors([di / max(li, 1e-12)], [z])[0].as_quat()
             for di, li in zip(d, length, strict=True)]
    return rr.Capsules3D(lengths=length, radii=r, translations=a, quaternions=quats,
                         colors=[(230, 130, 30)])


def log_arm(rec: Any, prefix: str, robot: Robot, q: FloatArray, reading: float) -> FloatArray:
    """The arm of ``robot`` (its geometric model) at joint angles q (6,) rad on the
    current time: ``<prefix>/links`` the joint origins as a line strip to the stylus,
    ``<prefix>/arm`` the collision capsules (:func:`calib.clearance.link_segments`),
    ``<prefix>/stylus`` the stylus-ball centre at ``reading`` m. Returns that centre (3,)."""
    import rerun as rr

    kin = robot.kin_vector()
    q2 = np.asarray(q, dtype=float).reshape(1, -1)
    frames = chain(kin, q2).frames[0]
    tip = stylus(kin, q2, np.array([reading]))[0]
    rec.log(f"{prefix}/links", rr.LineStrips3D([np.vstack([frames[:, :3, 3], tip])]))
    rec.log(f"{prefix}/stylus", rr.Points3D([tip], radii=0.004))
    a, b, r = link_segments(robot, q2)
    rec.log(f"{prefix}/arm", capsules(a[0], b[0], r))
    return np.asarray(tip)


def residual_colours(residuals_m: FloatArray, red_m: float) -> FloatArray:
    """RGB (N, 3) uint8 of residuals (N,) m: green at 0, yellow at red_m / 2, red at
    |r| >= red_m."""
    t = np.clip(np.abs(np.asarray(residuals_m, dtype=float)) / red_m, 0.0, 1.0)[:, None]
    green, yellow, red = (np.array(c, dtype=float) for c in
                          ((40, 180, 60), (230, 200, 30), (220, 40, 40)))
    rgb = np.where(t < 0.5, green + (yellow - green) * 2 * t, yellow + (red - yellow)
                   * (2 * t - 1))
    return np.asarray(np.round(rgb), dtype=np.uint8)


def log_touches(rec: Any, name: str, points_m: FloatArray, residuals_m: FloatArray,
                red_m: float) -> None:
    """Touch points (N, 3) m (static) at ``cell/touches/<name>``, coloured by |residual|
    (N,) m (:func:`residual_colours`), ``residual_mm`` beside them."""
    import rerun as rr

    r = np.asarray(residuals_m, dtype=float)
    rec.log(f"{CELL}/touches/{name}",
            rr.Points3D(np.asarray(points_m), colors=residual_colours(r, red_m), radii=0.003),
            rr.AnyValues(residual_mm=r * 1e3), static=True)


def log_cell(rec: Any, train: Problem, test: Problem, x: FloatArray) -> None:
    """The 3-D cell of a calibration under the parameters x (P,) of the problem
    ``train`` (a :class:`calib.problem.Problem`; ``test`` the held-out touches'): the
    fixture at the calibrated face planes, every touch coloured by its residual (red at
    :data:`RESIDUAL_RED_SIGMA` noise sigmas) and the calibrated arm at each held-out
    touch on the 'touch' timeline (the index of ``fit/residuals``)."""
    log_fixture(rec, f"{CELL}/gauge", train.gauge, train.face_planes(x))
    red = RESIDUAL_RED_SIGMA * train.noise
    for name, p in (("training", train), ("held_out", test)):
        if len(p.samples):
            log_touches(rec, name, p.stylus_points(x), p.residuals(x), red)
    robot = train.robot_at(x)
    for k, (q, reading) in enumerate(zip(test.samples.q, test.samples.reading,
                                         strict=True)):
        rec.set_time("touch", sequence=k)
        log_arm(rec, f"{CELL}/robot", robot, q, float(reading))


# --- the error field ----------------------------------------------------------------


def log_error_field(rec: Any, path: str, origins_m: FloatArray, tips_m: FloatArray, *,
                    colour: tuple[int, int, int] = ARROW_COLOURS["calibrated"],
                    failed: Sequence[bool] | NDArray[np.bool_] | None = None,
                    magnify: float = ERROR_FIELD_MAGNIFY) -> None:
    """One arrow per pose (static) at ``error_field/<path>``: from origins (N, 3) m to
    tips (N, 3) m, drawn ``magnify`` times its length (``error_mm`` (N,) the true
    lengths and ``magnify`` logged beside). ``failed`` (N,) marks poses drawn red
    (e.g. a compensation that did not reach). The view of :func:`error_field_view`
    shows every path under ``error_field/``; e.g. the validation's physical arrows
    after compensation: ``log_error_field(rec, "after/truth", nominal_ball,
    tracked_ball, colour=ARROW_COLOURS["truth"])``."""
    import rerun as rr

    o = np.asarray(origins_m, dtype=float).reshape(-1, 3)
    d = np.asarray(tips_m, dtype=float).reshape(-1, 3) - o
    colours = np.tile(np.array(colour, dtype=np.uint8), (len(o), 1))
    if failed is not None:
        colours[np.asarray(failed, dtype=bool)] = ARROW_COLOURS["failed"]
    rec.log(f"{ERROR_FIELD}/{path.strip('/')}",
            rr.Arrows3D(origins=o, vectors=d * magnify, colors=colours, radii=0.002),
            rr.AnyValues(error_mm=np.linalg.norm(d, axis=1) * 1e3, magnify=float(magnify)),
            static=True)


def log_workspace_error_field(rec: Any, nominal: Robot, calibrated: Robot, q: FloatArray,
                              truth_m: FloatArray | None = None) -> None:
    """The error field over workspace poses q (M, 6) rad (reading 0), from the nominal
    model's stylus centres: ``before/calibrated`` to the calibrated model's prediction
    at the same joints, ``before/truth`` to the physical truth (M, 3) m where given (raw,
    in the base frame: the calibrated model's frame is not pinned, so its arrows and the
    truth's can differ by a rigid motion), and ``after/calibrated`` to the calibrated
    prediction at the compensated joints (:func:`calib.model.compensate_joints`: the
    model's own view, zero up to the solve's residual; poses it did not reach in red).
    The physical arrows after compensation need the tracker at the compensated joints:
    the validation logs them (``after/truth``) with :func:`log_error_field`."""
    from calib.model import compensate_joints

    q = np.atleast_2d(np.asarray(q, dtype=float))
    intent = predict(nominal, q).ball
    log_error_field(rec, "before/calibrated", intent, predict(calibrated, q).ball)
    if truth_m is not None:
        log_error_field(rec, "before/truth", intent, truth_m, colour=ARROW_COLOURS["truth"])
    comp = compensate_joints(calibrated, nominal, q)
    log_error_field(rec, "after/calibrated", intent, predict(calibrated, comp.q).ball,
                    failed=~np.asarray(comp.ok, dtype=bool))


# --- the blueprint ------------------------------------------------------------------


def error_field_view(fixture: str | None = f"/{CELL}/gauge", *,
                     paths: Sequence[str] | None = None, name: str | None = None) -> Any:
    """The 3-D view of everything under ``error_field/``, or of the ``paths`` under it
    only (e.g. ``["before/truth", "after/truth"]``), and of the ``fixture`` entities if
    given, for a blueprint; ``name`` its title (default: what the arrows go to)."""
    import rerun.blueprint as rrb

    fields = ([f"+ /{ERROR_FIELD}/**"] if paths is None else
              [f"+ /{ERROR_FIELD}/{p.strip('/')}" for p in paths])
    contents = fields + ([f"+ {fixture}/**"] if fixture else [])
    return rrb.Spatial3DView(
        name=name or f"error field (arrows x{ERROR_FIELD_MAGNIFY:g}): nominal -> "
                     "calibrated, -> truth", origin="/", contents=contents)


def calibration_blueprint(metrics: Sequence[str], *, held_out: bool = True,
                          error_field: bool = True) -> Any:
    """The layout of calibration.rrd: the cell and the error field (tabs) beside the
    held-out residual and reading series, the cost curves (timeline 'iteration') and one
    bar chart per metric in ``metrics`` (the ``fit/metrics/<metric>`` logged). Without
    ``held_out`` touches there are no series, without ``error_field`` no field view."""
    import rerun.blueprint as rrb

    spaces = [rrb.Spatial3DView(name="cell: fixture, arm, touches by |residual|",
                                origin="/", contents=[f"+ /{CELL}/**"])]
    if error_field:
        spaces.append(error_field_view())
    series = [rrb.TimeSeriesView(name="held-out residuals (mm)",
                                 origin=f"/{PREFIX}/residuals"),
              rrb.TimeSeriesView(name="held-out readings (mm)",
                                 origin=f"/{PREFIX}/readings_mm")] if held_out else []
    costs = [rrb.TimeSeriesView(name="log10 cost (timeline iteration)",
                                origin=f"/{PREFIX}/log10_cost"),
             rrb.TimeSeriesView(name="cost (timeline iteration)", origin=f"/{PREFIX}/cost")]
    bars = [rrb.BarChartView(name=m, origin=f"/{PREFIX}/metrics/{m}") for m in metrics]
    plots = [rrb.Tabs(*tabs) for tabs in (series, costs) if tabs]
    plots.append(rrb.Tabs(*bars, rrb.TextDocumentView(name="methods (bar order)",
                                                      origin=f"/{PREFIX}/metrics/methods")))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Tabs(*spaces, active_tab=0), rrb.Vertical(*plots),
                       column_shares=[3, 2]),
        rrb.TimePanel(timeline="touch"))


# --- the validation (validation.rrd) -------------------------------------------------


def log_validation(rec: Any, program: ValidationProgram, before: FloatArray,
                   after: FloatArray, figures: dict[str, Any], gauge: Gauge) -> list[str]:
    """validation.rrd's entities (all static) of a twin validation: ``program`` (a
    :class:`calib.validation.Program`, M rows), the tracked tool centre points (M, 3) m
    at its nominal (``before``) and compensated (``after``) joint targets, ``figures``
    its :func:`calib.validation.judge` dictionary:

    - ``cell/gauge/...``: the fixture at its nominal planes (:func:`log_fixture`);
    - ``error_field/<before|after>/truth``: one arrow per workspace pose from the nominal
      intent (the nominal model's tool centre point) to the tracked position, raw (base
      frame); ``.../truth_aligned``: to the tracked position moved by the condition's
      frame fit (:func:`calib.validation.frame_fit`, the aligned figures' frame); after
      compensation the rows whose solve failed are red (:func:`log_error_field`);
    - ``validation/cube/commanded``: the ISO 9283 cube's P1..P5 (labelled);
      ``validation/cube/<before|after>``: the attained positions of every cycle (raw),
      ``error_mm`` beside them (distance from the commanded pose);
    - ``validation/metrics/<frame>_<figure>`` (:func:`log_metric_bars`, bars ``before``,
      ``after``): AP (worst pose), |AD| (worst pair) and the workspace RMS, aligned
      and raw, in mm.

    Returns the metric names (for :func:`validation_blueprint`)."""
    import rerun as rr

    from calib.iso9283 import POSE_NAMES
    from calib.validation import frame_fit, judged_rows

    log_fixture(rec, f"{CELL}/gauge", gauge)
    n = program.n_cube
    intent = program.target[n:, :3, 3]
    failed = ~np.asarray(program.compensation.ok, dtype=bool)[n:]
    ws = judged_rows(program)
    attained = {"before": np.asarray(before, dtype=float),
                "after": np.asarray(after, dtype=float)}
    for cond, att in attained.items():
        rot, t = frame_fit(program, att, ws)
        mark = failed if cond == "after" else None
        log_error_field(rec, f"{cond}/truth", intent, att[n:], colour=ARROW_COLOURS["truth"],
                        failed=mark)
        log_error_field(rec, f"{cond}/truth_aligned", intent, att[n:] @ rot.T + t,
                        colour=ARROW_COLOURS["truth"], failed=mark)
    cube = program.cube
    rec.log(f"{VALIDATION}/cube/commanded",
            rr.Points3D(cube.positions, labels=list(POSE_NAMES), radii=0.006,
                        colors=[CUBE_COLOURS["commanded"]]), static=True)
    commanded = np.tile(cube.positions, (program.cycles, 1))
    for cond, att in attained.items():
        rec.log(f"{VALIDATION}/cube/{cond}",
                rr.Points3D(att[:n], radii=0.003, colors=[CUBE_COLOURS[cond]]),
                rr.AnyValues(error_mm=np.linalg.norm(att[:n] - commanded, axis=1) * 1e3),
                static=True)
    table = {f"{frame}_{name}": {cond: float(figures[cond][frame][part][key])
                                 for cond in attained}
             for frame in ("aligned", "raw")
             for name, part, key in (("ap_max_mm", "cube", "ap_max_mm"),
                                     ("ad_max_abs_mm", "cube", "ad_max_abs_mm"),
                                     ("workspace_rms_mm", "workspace", "rms_mm"))}
    log_metric_bars(rec, list(attained), table, prefix=f"{VALIDATION}/metrics")
    return list(table)


def validation_blueprint(metrics: Sequence[str]) -> Any:
    """The layout of validation.rrd (:func:`log_validation`): the error field to the
    physical truth in the aligned frame (opening tab) and raw, and the ISO 9283 cube
    (tabs), beside one bar chart (before, after) per metric of ``metrics``."""
    import rerun.blueprint as rrb

    spaces = [
        error_field_view(paths=["before/truth_aligned", "after/truth_aligned"],
                         name=f"error field to the physical truth, aligned frame (arrows "
                              f"x{ERROR_FIELD_MAGNIFY:g}): nominal targets / compensated"),
        error_field_view(paths=["before/truth", "after/truth"],
                         name=f"error field to the physical truth, raw base frame (arrows "
                              f"x{ERROR_FIELD_MAGNIFY:g})"),
        rrb.Spatial3DView(name="ISO 9283 cube: commanded P1..P5, attained before / after",
                          origin="/", contents=[f"+ /{VALIDATION}/cube/**",
                                                f"+ /{CELL}/gauge/**"])]
    bars = [rrb.BarChartView(name=f"{m} (0 before, 1 after)",
                             origin=f"/{VALIDATION}/metrics/{m}") for m in metrics]
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Tabs(*spaces, active_tab=0),
        rrb.Tabs(*bars, rrb.TextDocumentView(name="bar order",
                                             origin=f"/{VALIDATION}/metrics/methods")),
        column_shares=[3, 2]))


def write_validation_rrd(path: str | Path, program: ValidationProgram, before: FloatArray,
                         after: FloatArray, figures: dict[str, Any], gauge: Gauge) -> None:
    """validation.rrd (:func:`log_validation` and :func:`validation_blueprint`) written
    to a temporary file renamed over ``path`` when complete."""
    from calib.report import replacing

    with replacing(path) as tmp:
        rec = open_recording(tmp)
        try:
            send_blueprint(rec, validation_blueprint(
                log_validation(rec, program, before, after, figures, gauge)))
            rec.flush()
        finally:
            rec.disconnect()  # closes the file sink (writes the .rrd footer)


def send_blueprint(rec: Any, blueprint: Any) -> None:
    """Send ``blueprint`` to the recording's sinks as the active and default layout (a
    file sink stores it in the .rrd, as a blueprint store beside the recording)."""
    rec.send_blueprint(blueprint, make_active=True, make_default=True)


# --- reading a blueprint back -------------------------------------------------------


@dataclass(frozen=True)
class BlueprintView:
    """One view of a blueprint read back from an .rrd: its display name, class
    ('3D', 'TimeSeries', 'BarChart', 'TextDocument', ...), origin and content queries
    (Rerun's query expressions, e.g. ``+ /cell/**`` or ``$origin/**``)."""

    name: str
    kind: str
    origin: str
    contents: tuple[str, ...]

    def queries(self) -> list[tuple[bool, str]]:
        """The content rules as (include, entity-path pattern), ``$origin`` resolved."""
        out = []
        for rule in self.contents:
            rule = rule.strip()
            include = not rule.startswith("-")
            rule = rule.lstrip("+-").strip().replace("$origin", self.origin)
            out.append((include, "/" + rule.strip("/").replace("//", "/")))
        return out

    def includes(self, entity: str) -> bool:
        """The view's content rules include the entity path ``entity`` (exclusions
        aside)."""
        return any(inc and _matches("/" + entity.strip("/"), rule)
                   for inc, rule in self.queries())

    def missing(self, entities: Sequence[str]) -> list[str]:
        """The origin and the including rules that match no entity of ``entities``
        (paths as the recording names them, e.g. ``/cell/touches/training``): a view
        on nothing."""
        paths = ["/" + e.strip("/") for e in entities]
        out = []
        origin = "/" + self.origin.strip("/")
        if not any(_under(p, origin) for p in paths):
            out.append(f"origin {self.origin}")
        out += [rule for include, rule in self.queries()
                if include and not any(_matches(p, rule) for p in paths)]
        return out


@dataclass(frozen=True)
class RecordingBlueprint:
    """The blueprint of an .rrd: its views in layout order (depth first from the
    viewport's root container) and the time panel's timeline."""

    views: tuple[BlueprintView, ...]
    timeline: str | None


def _under(path: str, root: str) -> bool:
    """``path`` is ``root`` or below it (entity paths with a leading '/')."""
    return root == "/" or path == root or path.startswith(root.rstrip("/") + "/")


def _matches(path: str, rule: str) -> bool:
    """``path`` matches a content rule: ``p/**`` is p and everything below, else exact."""
    if rule.endswith("/**"):
        return _under(path, rule[:-3] or "/")
    return path == rule


def _first(value: Any) -> Any:
    """A component cell's single value (Rerun stores every cell as a list)."""
    while isinstance(value, list) and len(value) == 1:
        value = value[0]
    return value


def read_blueprint(path: str | Path) -> RecordingBlueprint | None:
    """The blueprint stored in the .rrd file ``path`` (Rerun's reader: the last values
    of its blueprint store), or None if it holds none. A file Rerun cannot read is a
    :class:`calib.errors.DataError`."""
    from rerun.chunk import RrdReader

    try:
        reader = RrdReader(str(path))
        stores = reader.blueprints()
        if not stores:
            return None
        rows: dict[str, dict[str, Any]] = {}
        for c in reader.stream(store=stores[-1]).to_chunks():
            batch = c.to_record_batch()
            cells = rows.setdefault(str(c.entity_path).strip("/"), {})
            for name in batch.schema.names:
                if ":" in name:
                    values = batch.column(name).to_pylist()
                    if values and values[-1] is not None:
                        cells[name] = values[-1]
    except Exception as err:  # rerun raises its own error types for a damaged file
        raise DataError(f"{path}: not a readable Rerun recording ({err})") from None

    def view(key: str) -> BlueprintView:
        cells = rows.get(key, {})
        contents = rows.get(f"{key}/ViewContents", {}).get("ViewContents:query", [])
        return BlueprintView(str(_first(cells.get("ViewBlueprint:display_name", key))),
                             str(_first(cells.get("ViewBlueprint:class_identifier", "?"))),
                             str(_first(cells.get("ViewBlueprint:space_origin", "/"))),
                             tuple(str(q) for q in contents))

    def walk(key: str) -> list[BlueprintView]:
        if key.startswith("view/"):
            return [view(key)]
        children = rows.get(key, {}).get("ContainerBlueprint:contents", [])
        return [v for child in children for v in walk(str(child).strip("/"))]

    root = _first(rows.get("viewport", {}).get("ViewportBlueprint:root_container"))
    views = walk(f"container/{uuid.UUID(bytes=bytes(root))}") if root else []
    timeline = _first(rows.get("time_panel", {}).get("TimePanelBlueprint:timeline"))
    return RecordingBlueprint(tuple(views), None if timeline is None else str(timeline))
