"""Golden images: each case's grade compared by pixels with OIIO's thresholds (see cases.py)."""

import pytest

from tests.golden.cases import CASES, compare, render


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_golden(case):
    ok, msg = compare(case, render(case))
    assert ok, msg + " (result and a ×20 diff are in tests/golden/failed/)"
