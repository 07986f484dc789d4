"""The accuracy metrics' rigid alignment, and the held-out split the fit is judged on."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.fit import held_out_count, training_share
from calib.metrics import kabsch
from calib.samples import Samples, held_out, save_samples, seeded_split
from rig.cli import main
from tests.conftest import GAUGES, ROBOT, scenario


@pytest.mark.parametrize("shape", ["planar", "collinear", "general"])
def test_kabsch_returns_a_proper_rotation_for_degenerate_point_sets(shape: str) -> None:
    """Issue 11 item 10: the reflection fix used np.sign(det), which is 0 for a zero
    determinant (a singular 'rotation'). Coplanar and collinear sets leave an axis
    free: a reflection through their plane fits them as exactly as a rotation does, so
    an alignment that does not enforce det +1 can return one. Known answer: b = R a + t
    with a proper R; any returned R must be proper and map a onto b."""
    rng = np.random.default_rng(5)
    for trial in range(50):
        if shape == "planar":
            a = np.column_stack([rng.normal(size=(12, 2)), np.zeros(12)])
        elif shape == "collinear":
            a = np.outer(rng.normal(size=12), rng.normal(size=3))
        else:
            a = rng.normal(size=(12, 3))
        rot_true = Rotation.random(random_state=trial).as_matrix()
        t_true = rng.normal(size=3)
        b = a @ rot_true.T + t_true
        rot, t = kabsch(a, b)
        assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-9), (shape, trial)
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-9)
        np.testing.assert_allclose(a @ rot.T + t, b, atol=1e-9)
        if shape == "general":       # fully determined: the rotation itself comes back
            np.testing.assert_allclose(rot, rot_true, atol=1e-9)


def test_a_seeded_split_holds_out_35_or_a_quarter_and_says_which() -> None:
    """Issue 11 item 10: the 35-of-N split was silently capped at N // 4."""
    for n in (20, 64, 120, 139, 140, 400):
        want = 35 if n >= 140 else n // 4
        assert int(np.sum(seeded_split(n, seed=3) == "test")) == want, n
        count, why = held_out(n)
        assert count == want and why.startswith(f"{want} of {n} held out"), (n, why)
        assert ("capped at N//4" in why) == (n < 140), why


def test_a_sessions_held_out_count_is_what_its_export_holds_out() -> None:
    """held_out_count said max(10, N // 4) while the split it feeds held out N // 4
    below 40 touches (10 promised, 5 held out of 20)."""
    for n in range(12, 81):
        assert n - int(np.sum(training_share(n, seed=1))) == held_out_count(n), n


def test_calibrate_names_the_held_out_count_and_why(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """64 touches without a split column: 16 held out, and the report and the console
    say so and why (not the README's 35)."""
    s = scenario("plate_block_angles", 2, n_train=64, n_test=0).samples
    save_samples(Samples(s.sample_id, s.face, s.q, s.reading), tmp_path / "s.csv")
    code = main(["calibrate", "--robot", str(ROBOT), "--gauge",
                 str(GAUGES / "plate_block_angles.yaml"), "--samples", str(tmp_path / "s.csv"),
                 "--out", str(tmp_path / "out")])
    out = capsys.readouterr().out
    assert code == 0, out
    inputs = json.loads((tmp_path / "out" / "report.json").read_text())["inputs"]
    assert (inputs["n_train"], inputs["n_test"]) == (48, 16)
    assert "16 of 64 held out (35 asked for, capped at N//4" in inputs["split"], inputs
    assert "held-out touches: seeded (seed 0): 16 of 64 held out" in out, out
