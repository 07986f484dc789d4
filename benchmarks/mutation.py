#!/usr/bin/env python3
"""Mutation score of the calibration core (issue 11, item 14), with mutmut 3.

For each module it copies the tree (calib, drivers, sim, rig, scripts, tests, configs,
examples, pyproject.toml) into a scratch directory, writes a ``[mutmut]`` section in that
copy's ``setup.cfg`` naming the module (``only_mutate``) and a fast, targeted selection of
the calib unit tests (no subprocess, end-to-end or twin tests), runs ``mutmut run`` there
with one worker, and prints per module: killed / survived / timeout / no tests / total and
the score, then each survivor as ``file:line  old -> new`` with mutmut's mutant name (see
it whole with ``mutmut show NAME``, or all of them with ``mutmut browse``, run in the
module's directory of a kept work directory, e.g. ``WORKDIR/calib_kinematics``). The
repository itself is never modified; mutmut makes its own ``mutants/`` copy inside the
scratch directory.

    .venv/bin/python benchmarks/mutation.py                                # the whole core
    .venv/bin/python benchmarks/mutation.py --modules calib/kinematics.py
    .venv/bin/python benchmarks/mutation.py --modules calib/metrics.py \\
        --tests tests/calib/test_metrics.py --workdir /tmp/mut --keep

Score = (killed + timeout) / total; "no tests" (no selected test calls the function) counts
as not killed. Modules that do not exist (e.g. ``calib/objective.py`` before it lands) are
skipped with a note. Run time with one worker on this shared 2-core machine: about 6 min
for kinematics.py, metrics.py and problem.py together (1,234 mutants); fit.py (1,031
mutants, each survivor re-running the fits that cover it) more than 20 min; the
estimators longer still (test_estimators.py runs every method); issue 13's model.py
(556 mutants) about 3 min, iso9283.py (234) 1 min, validation.py (451) 5 min and
export.py (932) 5 min. Narrow a run with
``--only 'calib.fit.x_posterior*'`` (mutmut's mutant-name globs). mutmut 3 does not
mutate decorated functions: the ``@register``-ed estimator entry points are not scored,
only the helpers they call.

This is a benchmark, not a test: pytest collects only ``tests/`` (``testpaths``).
"""

from __future__ import annotations

import argparse
import difflib
import json
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the console script beside this interpreter (mutmut warns against `python -m mutmut`)
_BESIDE = Path(sys.executable).parent / "mutmut"
MUTMUT = str(_BESIDE) if _BESIDE.is_file() else (shutil.which("mutmut") or "mutmut")

DEFAULT_MODULES = [
    "calib/kinematics.py",
    "calib/metrics.py",
    "calib/problem.py",
    "calib/objective.py",
    "calib/fit.py",
    "calib/estimators/*.py",
    "calib/model.py",
    "calib/configuration.py",
    "calib/iso9283.py",
    "calib/validation.py",
    "calib/export.py",
]

# Copied beside the mutated package so the tests import as they do in the repository.
COPIED = ["calib", "drivers", "sim", "rig", "scripts", "benchmarks", "configs", "examples"]

# Per module, the calib unit tests that exercise it (fast, in-process); a module not named
# here gets FALLBACK_TESTS. mutmut runs, per mutant, only the selected tests that call the
# mutated function, stopping at the first failure.
FAST_UNIT = [
    "tests/calib/test_posterior.py",
    "tests/calib/test_kinematics.py",
    "tests/calib/test_metrics.py",
    "tests/calib/test_metrics_by_hand.py",
    "tests/calib/test_objective.py",
    "tests/calib/test_objective_contract.py",
    "tests/calib/test_problem.py",
    "tests/calib/test_constraints.py",
    "tests/calib/test_fit.py",
    "tests/calib/test_sckf.py",
    "tests/calib/test_identifiability.py",
]
TESTS: dict[str, list[str]] = {
    "calib/kinematics.py": [
        "tests/calib/test_kinematics.py",
        "tests/calib/test_ik.py",
    ],
    "calib/metrics.py": [
        "tests/calib/test_metrics.py",
        "tests/calib/test_metrics_by_hand.py",
        "tests/calib/test_fit.py",
    ],
    "calib/problem.py": [
        "tests/calib/test_problem.py",
        "tests/calib/test_kinematics.py",
        "tests/calib/test_constraints.py",
        "tests/calib/test_fit.py",
    ],
    "calib/objective.py": FAST_UNIT,
    # not test_robust.py: its robust fits make each survivor cost ~15 s (run it with
    # --tests to score the IRLS path)
    "calib/fit.py": [
        "tests/calib/test_fit.py",
        "tests/calib/test_posterior.py",
        "tests/calib/test_constraints.py",
        "tests/calib/test_identifiability.py",
    ],
    # the shared ending, gate, at-bound report and dispatch, by hand (test_estimators.py
    # runs every method: add it with --tests to score base.py through the estimators)
    "calib/estimators/base.py": ["tests/calib/test_estimators_base.py"],
    # issue 13's core: prediction and compensation, the ISO 9283 cube, the validation's
    # program and judgement, the exports (not tests/rig/test_validate.py or
    # test_export_cmd.py: twin sessions and the CLI)
    "calib/model.py": ["tests/calib/test_model.py", "tests/calib/test_configuration.py"],
    "calib/configuration.py": ["tests/calib/test_configuration.py"],
    "calib/iso9283.py": ["tests/calib/test_iso9283.py"],
    "calib/validation.py": ["tests/calib/test_validation.py"],
    "calib/export.py": ["tests/calib/test_export.py"],
}
FALLBACK_TESTS = [*FAST_UNIT, "tests/calib/test_estimators.py"]


@dataclass
class Survivor:
    """One mutant no selected test killed: where (1-based line) and what changed."""

    name: str
    status: str
    line: int | None
    change: str


@dataclass
class Score:
    """mutmut's verdicts for one module."""

    module: str
    counts: dict[str, int] = field(default_factory=dict)
    survivors: list[Survivor] = field(default_factory=list)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    @property
    def detected(self) -> int:
        return self.counts.get("killed", 0) + self.counts.get("timeout", 0)


def expand_modules(patterns: list[str]) -> list[str]:
    """Module paths relative to the repository, globs expanded; missing ones noted on
    stderr and skipped."""
    out: list[str] = []
    for pattern in patterns:
        hits = sorted(ROOT.glob(pattern)) if any(c in pattern for c in "*?[") else [
            ROOT / pattern
        ]
        hits = [h for h in hits if h.is_file()]
        if not hits:
            print(f"mutation: skipping {pattern}: no such file", file=sys.stderr)
        out += [h.relative_to(ROOT).as_posix() for h in hits if h.name != "__init__.py"
                or h.stat().st_size > 0]
    return list(dict.fromkeys(out))


def tests_for(module: str, override: list[str] | None) -> list[str]:
    """The test files (existing ones only) selected for ``module``."""
    wanted = override or TESTS.get(module, FALLBACK_TESTS)
    return [t for t in wanted if (ROOT / t).is_file()]


def prepare(work: Path, module: str, tests: list[str]) -> None:
    """Copy the tree into ``work`` and write the mutmut configuration there."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "mutants", ".pytest_cache")
    package = module.split("/", 1)[0]         # mutmut's source_paths: calib, rig, ...
    for name in ["tests", *COPIED]:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, work / name, ignore=ignore)
    shutil.copy2(ROOT / "pyproject.toml", work / "pyproject.toml")
    also = "".join(f"\n    {n}" for n in COPIED if n != package and (ROOT / n).is_dir())
    selected = "".join(f"\n    {t}" for t in tests)
    # one line per argument: mutmut splits list options on newlines
    (work / "setup.cfg").write_text(
        "[mutmut]\n"
        f"source_paths = {package}\n"
        f"only_mutate = {module}\n"
        f"also_copy ={also}\n"
        f"pytest_add_cli_args_test_selection ={selected}\n"
        "pytest_add_cli_args =\n    -n\n    0\n    -p\n    no:cacheprovider\n"
        "use_git_change_detection = false\n",
        encoding="utf-8",
    )


NOTHING_COVERED = "could not find any test case for any mutant"
"""mutmut's message (exit 1) when no selected test calls any mutated function."""


def mutmut(work: Path, *args: str, log: Path | None = None) -> str:
    """Run ``mutmut ARGS`` in ``work``; its stdout (or, with ``log``, write it there).
    A run in which no selected test reaches any mutant is not a failure: its mutants are
    scored 'no tests'."""
    cmd = [MUTMUT, *args]
    if log is None:
        done = subprocess.run(cmd, cwd=work, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise SystemExit(f"mutation: {' '.join(args)} failed in {work}:\n{done.stderr}")
        return done.stdout
    with log.open("w", encoding="utf-8") as fh:
        code = subprocess.run(cmd, cwd=work, stdout=fh, stderr=subprocess.STDOUT,
                              check=False).returncode
    text = log.read_text(encoding="utf-8", errors="replace")
    if code != 0 and NOTHING_COVERED in text:
        print(f"mutation: no selected test reaches {work.name}'s mutants", file=sys.stderr)
    elif code != 0:
        tail = text[-3000:]
        raise SystemExit(f"mutation: mutmut {' '.join(args)} failed in {work} "
                         f"(exit {code}); end of {log}:\n{tail}")
    return ""


def _diff_lines(diff: list[str]) -> str:
    old = [d[1:].strip() for d in diff if d.startswith("-") and not d.startswith("---")]
    new = [d[1:].strip() for d in diff if d.startswith("+") and not d.startswith("+++")]
    return f"{' / '.join(old)}  ->  {' / '.join(new) or '(removed)'}"


def changes_from_spans(work: Path, module: str) -> dict[str, str]:
    """``old -> new`` per mutant name, read from mutmut's mutated copy of ``module`` and
    its ``.spans`` index (one read, instead of one ``mutmut show`` per survivor); empty
    when that index is missing or of another format (then ``mutmut show`` is asked)."""
    src, index = work / "mutants" / module, work / "mutants" / f"{module}.spans"
    if not (src.is_file() and index.is_file()):
        return {}
    data = json.loads(index.read_text(encoding="utf-8"))
    if data.get("version") != 1:
        return {}
    spans: dict[str, list[int]] = data["spans"]
    lines = src.read_text(encoding="utf-8").splitlines()
    prefix = module.removesuffix(".py").replace("/", ".") + "."
    out: dict[str, str] = {}
    for key, (a, b) in spans.items():
        base, sep, tag = key.rpartition("__mutmut_")
        orig = spans.get(f"{base}__mutmut_orig")
        if not sep or tag == "orig" or orig is None:
            continue
        old = lines[orig[0]:orig[1]]
        new = [line.replace(key, f"{base}__mutmut_orig") for line in lines[a:b]]
        out[prefix + key] = _diff_lines(list(difflib.unified_diff(old, new, lineterm="")))
    return out


def change_of(work: Path, name: str) -> str:
    """The mutated line as ``old -> new``, from ``mutmut show``'s diff."""
    diff = mutmut(work, "show", name).splitlines()
    return _diff_lines(diff)


def score(work: Path, module: str) -> Score:
    """Read mutmut's verdicts for ``module`` from ``work``."""
    result = Score(module)
    meta = work / "mutants" / f"{module}.meta"
    spans: dict[str, list[int]] = {}
    if meta.is_file():
        data = json.loads(meta.read_text(encoding="utf-8"))
        spans = {**data.get("removed_span_by_key", {}), **data.get("source_span_by_key", {})}
    changes = changes_from_spans(work, module)
    for row in mutmut(work, "results", "--all", "true").splitlines():
        name, sep, status = row.strip().rpartition(": ")
        if not sep or "__mutmut_" not in name:
            continue
        result.counts[status] = result.counts.get(status, 0) + 1
        if status not in ("killed", "timeout"):
            span = spans.get(name)
            change = changes.get(name) or change_of(work, name)
            result.survivors.append(Survivor(name, status, span[0] if span else None, change))
    return result


def report(s: Score) -> None:
    """Print one module's score and survivors."""
    c = s.counts
    pct = f"{100.0 * s.detected / s.total:.1f}%" if s.total else "n/a (no mutant reached)"
    named = ("killed", "survived", "timeout", "no tests")
    other = s.total - sum(c.get(k, 0) for k in named)
    print(f"\n{s.module}: " + "  ".join(f"{k} {c.get(k, 0)}" for k in named)
          + f"  other {other}  total {s.total}  score {pct}")
    for v in sorted(s.survivors, key=lambda v: (v.line or 0, v.name)):
        where = f"{s.module}:{v.line}" if v.line else s.module
        print(f"  {where:<28} {v.status:<9} {v.change}   [{v.name.rsplit('.', 1)[-1]}]")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modules", nargs="+", default=DEFAULT_MODULES,
                    help="module paths or globs relative to the repository "
                         "(default: the calibration core)")
    ap.add_argument("--tests", nargs="+", default=None,
                    help="test files to select for every module (default: per module)")
    ap.add_argument("--workdir", type=Path, default=None,
                    help="scratch directory, kept (default: a new temporary one, removed "
                         "at the end unless --keep)")
    ap.add_argument("--keep", action="store_true",
                    help="keep the temporary scratch directory (for `mutmut show`/`browse`)")
    ap.add_argument("--only", nargs="+", default=[], metavar="GLOB",
                    help="mutmut mutant-name globs to run, e.g. 'calib.fit.x_loss_rho*' "
                         "(default: every mutant of the module); the others count as "
                         "'not checked'")
    ap.add_argument("--max-children", type=int, default=1,
                    help="mutmut workers (default 1: the machine is shared)")
    args = ap.parse_args(argv)
    modules = expand_modules(args.modules)
    if not modules:
        print("mutation: no module to mutate", file=sys.stderr)
        return 2
    base = args.workdir or Path(tempfile.mkdtemp(prefix="dialcal-mutation-"))
    base.mkdir(parents=True, exist_ok=True)
    scores: list[Score] = []
    try:
        for module in modules:
            tests = tests_for(module, args.tests)
            work = base / module.replace("/", "_").removesuffix(".py")
            if work.exists():
                shutil.rmtree(work)
            work.mkdir()
            prepare(work, module, tests)
            print(f"mutation: {module} against {' '.join(tests)}", file=sys.stderr, flush=True)
            mutmut(work, "run", "--max-children", str(args.max_children), *args.only,
                   log=work / "mutmut-run.log")
            scores.append(score(work, module))
            report(scores[-1])
            sys.stdout.flush()
    finally:
        if not args.keep and args.workdir is None:
            shutil.rmtree(base, ignore_errors=True)
        elif scores:
            print(f"\nwork directory kept: {base}")
    total = sum(s.total for s in scores)
    detected = sum(s.detected for s in scores)
    if total:
        print(f"\nall: {detected} of {total} mutants detected ({100.0 * detected / total:.1f}%)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
