"""Golden images: each case's grade compared by pixels with OIIO's thresholds (see cases.py)."""

import pytest

from tests.golden.cases import CASES, compare, render


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_golden(case):
    ok, msg = compare(case, render(case))
    assert ok, msg + " (result and a ×20 diff are in tests/golden/failed/)"


def test_comparison_catches_a_small_change(tmp_path, monkeypatch):
    import tests.golden.cases as cases

    monkeypatch.setattr(cases, "FAILED_DIR", tmp_path)
    case = CASES[2]
    rgb = render(case)
    assert compare(case, rgb)[0]
    bumped = rgb.copy()
    bumped[10:20, 10:20] += 0.02  # above the 0.012 hard-fail threshold on 100 pixels
    ok, msg = compare(case, bumped)
    assert not ok and "max error 0.02" in msg
    assert (tmp_path / f"{case.name}.diff.exr").exists()
