"""Fixtures shared by the stage tests."""

import pytest

from nightpipe.stages import _native


@pytest.fixture(params=["native", "opencv"])
def kernel_path(request, monkeypatch):
    """Run a test with the compiled kernels and again with the OpenCV formulations (the compiled
    run is skipped where the extension was not built). Yields the path's name."""
    if request.param == "native":
        if not _native.available():
            pytest.skip("nightpipe._kernels was not built")
        monkeypatch.setenv(_native.ENV, "1")
    else:
        monkeypatch.setenv(_native.ENV, "0")
    yield request.param
