"""docs/design.md cannot silently rot: every repository path and every dotted module
reference it names exists, and every module of calib/, drivers/, sim/ and rig/ is named
in it at least once (a new module must be described; a deleted or renamed one must be
taken out of the design)."""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "design.md"
PACKAGES = ("calib", "drivers", "sim", "rig")
TOP = ("calib", "drivers", "sim", "rig", "scripts", "tests", "benchmarks", "configs",
       "docs", "examples")

# a repository path: `calib/fit.py`, `configs/robots/*.yaml`, `sim/emulators/`
_TOP, _PKG = "|".join(TOP), "|".join(PACKAGES)
PATH_RE = re.compile(rf"(?<![\w./-])((?:{_TOP})/[\w./*<>-]*)")
# a dotted reference into our packages: calib.fit.rejection, rig.devices.Devices.begin_touch
DOTTED_RE = re.compile(rf"(?<![\w./-])((?:{_PKG})(?:\.[A-Za-z_]\w*)+)")


@cache
def _top_names(path: Path) -> dict[str, ast.AST]:
    """Names bound at a module's top level (defs, classes, assignments, imports)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: dict[str, ast.AST] = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            out[node.name] = node
        elif isinstance(node, ast.Assign):
            for t in node.targets:
                if isinstance(t, ast.Name):
                    out[t.id] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out[node.target.id] = node
        elif isinstance(node, ast.Import | ast.ImportFrom):
            for a in node.names:
                out[(a.asname or a.name).split(".")[0]] = node
    return out


def _class_members(node: ast.ClassDef) -> set[str]:
    names: set[str] = set()
    for n in node.body:
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(n.name)
        elif isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name):
            names.add(n.target.id)
        elif isinstance(n, ast.Assign):
            names |= {t.id for t in n.targets if isinstance(t, ast.Name)}
    return names


def _module_file(parts: list[str]) -> Path | None:
    base = ROOT.joinpath(*parts)
    for cand in (base.with_suffix(".py"), base / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def dotted_problem(ref: str) -> str | None:
    """Why a dotted reference does not resolve (None when it does): the longest prefix
    that is a module of ours, then a top-level name of it, then (for a class) a member."""
    parts = ref.split(".")
    for k in range(len(parts), 0, -1):
        mod = _module_file(parts[:k])
        if mod is None:
            continue
        rest = parts[k:]
        if not rest:
            return None
        names = _top_names(mod)
        if rest[0] not in names:
            return f"{ref}: {mod.relative_to(ROOT)} defines no '{rest[0]}'"
        node = names[rest[0]]
        if len(rest) > 1 and isinstance(node, ast.ClassDef) \
                and rest[1] not in _class_members(node):
            return f"{ref}: class {rest[0]} has no member '{rest[1]}'"
        return None
    return f"{ref}: no such module"


def path_problem(ref: str) -> str | None:
    """Why a repository path named in the text does not exist (None when it does)."""
    ref = ref.rstrip(".,;:)")
    if "<" in ref:   # a pattern such as configs/robots/<name>.yaml: its folder must exist
        ref = ref[: ref.index("<")]
    if "*" in ref:
        return None if any(ROOT.glob(ref)) else f"{ref}: matches no file"
    return None if (ROOT / ref).exists() else f"{ref}: no such file or folder"


def problems(text: str) -> list[str]:
    """Every path and dotted reference in ``text`` that does not resolve."""
    out = [p for m in PATH_RE.findall(text) if (p := path_problem(m))]
    out += [p for m in DOTTED_RE.findall(text) if (p := dotted_problem(m))]
    return sorted(set(out))


def named_modules(text: str) -> set[Path]:
    """The module files ``text`` names, by path or by a dotted reference into them."""
    found: set[Path] = set()
    for m in PATH_RE.findall(text):
        p = ROOT / m.rstrip(".,;:)")
        if p.is_file():
            found.add(p)
        elif p.is_dir() and (p / "__init__.py").is_file():
            found.add(p / "__init__.py")
    for m in DOTTED_RE.findall(text):
        parts = m.split(".")
        for k in range(1, len(parts) + 1):
            mod = _module_file(parts[:k])
            if mod is not None:
                found.add(mod)
    return found


def test_design_md_is_in_the_repository() -> None:
    assert DESIGN.is_file(), "docs/design.md is the design of record"


def test_every_path_and_module_reference_in_design_md_exists() -> None:
    bad = problems(DESIGN.read_text(encoding="utf-8"))
    assert not bad, bad


def test_every_module_of_the_packages_is_named_in_design_md() -> None:
    named = named_modules(DESIGN.read_text(encoding="utf-8"))
    modules = sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")
                     if ".venv" not in p.parts)
    missing = [str(p.relative_to(ROOT)) for p in modules if p not in named]
    assert not missing, f"docs/design.md does not mention: {missing}"


def test_the_checks_catch_rot() -> None:
    # the same checks on a text with stale references must complain about each
    text = ("see `calib/no_such_module.py`, `calib.fit.no_such_function`, "
            "`rig.store.SessionStore.no_such_method`, `sim.nothing.here` and "
            "`configs/robots/*.json`; `calib/fit.py` and `calib.fit.fit_lm` are fine")
    bad = problems(text)
    assert len(bad) == 5, bad
    assert all(any(word in b for b in bad) for word in (
        "no_such_module", "no_such_function", "no_such_method", "sim.nothing", "*.json"))
    assert ROOT / "calib" / "fit.py" in named_modules(text)
    assert ROOT / "rig" / "jog.py" not in named_modules(text)
