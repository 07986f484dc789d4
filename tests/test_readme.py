"""The README's promises name the tests that back them: each named test must exist."""

from __future__ import annotations

import re

from tests.conftest import ROOT


def test_every_test_the_readme_names_exists() -> None:
    readme = (ROOT / "README.md").read_text()
    named = set(re.findall(r"`(test_\w+)`", readme))
    files = set(re.findall(r"`(tests/[\w/]+\.py)`", readme))
    assert len(named) >= 30, named            # the reliability section is there
    defined = {m for p in (ROOT / "tests").rglob("test_*.py")
               for m in re.findall(r"^(?:async )?def (test_\w+)", p.read_text(), re.M)}
    assert sorted(named - defined) == []
    assert sorted(f for f in files if not (ROOT / f).is_file()) == []


def test_mypy_checks_the_tests_and_they_hold_no_type_ignore() -> None:
    """README (Quick start): mypy checks tests/ too, with no type-ignore comment there."""
    import tomllib

    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]
    assert "tests" in conf["files"], conf
    ignore = re.compile(r"#\s*type:\s*ignore")
    found = [f"{p.relative_to(ROOT)}:{n}" for p in sorted((ROOT / "tests").rglob("*.py"))
             for n, line in enumerate(p.read_text().splitlines(), 1) if ignore.search(line)]
    assert found == [], found
