"""Golden-image cases: small synthetic inputs built in code, the graph each runs, and how to compare.

Each case's reference is ``tests/golden/ref/<name>.exr`` (half float, display code values 0..1),
made by ``make golden`` (``python -m tests.golden.regenerate``). Comparison uses OpenImageIO's
``ImageBufAlgo.compare`` with oiiotool-testsuite thresholds: a pixel fails above 0.004, the case
fails if more than 2 % of pixels fail or any pixel differs by more than 0.012 (hard fail).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

REF_DIR = Path(__file__).parent / "ref"
FAILED_DIR = Path(__file__).parent / "failed"

#: OIIO testsuite defaults: per-pixel fail threshold, share of failing pixels allowed, hard fail.
FAIL_THRESHOLD = 0.004
FAIL_PERCENT = 2.0
HARD_FAIL = 0.012


def _chart():
    from nightpipe.demo import night_test_chart

    xyzv, meta = night_test_chart(256)
    return xyzv, meta["fov_deg"]


def _starfield():
    rng = np.random.default_rng(7)
    H = W = 128
    img = np.zeros((H, W, 4), np.float32)
    img[...] = np.array([2.2e-4, 2.4e-4, 3.2e-4, 6.5e-4], np.float32)  # dark sky, bluish
    for _ in range(25):
        y, x = rng.integers(8, H - 8), rng.integers(8, W - 8)
        L = 10 ** rng.uniform(-1, 2.5)
        img[y, x] += np.array([L, L, 0.9 * L, 2.0 * L], np.float32)
    return img, 10.0


def _ramp():
    H, W = 64, 192
    Y = np.logspace(-4, 2, W, dtype=np.float32)[None, :].repeat(H, 0)
    rows = np.linspace(0, 1, H, dtype=np.float32)[:, None]
    x = 0.20 + 0.25 * rows  # chromaticity from blue to orange down the image
    y = 0.22 + 0.15 * rows
    X = x * Y / y
    Z = (1 - x - y) * Y / y
    from nightpipe.color import estimate_V_Larson1997

    xyz = np.stack([X, Y, Z], -1)
    return np.concatenate([xyz, estimate_V_Larson1997(xyz)[..., None]], -1).astype(np.float32), 30.0


def _grating():
    H, W = 128, 128
    xx = np.arange(W, dtype=np.float32)
    from nightpipe.stages._common import pixels_per_degree

    ppd = pixels_per_degree(W, 10.0)
    Y = 2e-3 * (1 + 0.2 * np.sin(2 * np.pi * 2.0 * xx / ppd))[None, :].repeat(H, 0)
    Y[H // 2:, :] = np.where(xx < W // 2, 2e-4, 2e-3)[None, :]
    img = np.stack([Y, Y, Y, 2.3 * Y], -1).astype(np.float32)
    return img, 10.0


@dataclass(frozen=True)
class Case:
    name: str
    make: Callable[[], tuple[np.ndarray, float]]
    stages: tuple  # for nightpipe.graph.chain_graph


CASES = [
    Case("chart_night", _chart, ("blueshift", "detail", "glare", "ward", "display")),
    Case("starfield_glare", _starfield, (("glare", {"psf": "scotopic"}), ("ward", {"lwa": 1e-3}), "display")),
    Case("ramp_blueshift", _ramp, ("blueshift", ("ward", {"lwa": 0.01}), "display")),
    Case("grating_detail_edge", _grating, (("detail", {"method": "edge-stopping"}), ("ward", {"lwa": 1e-3}), "display")),
    Case("grating_detail_jensen", _grating, (("detail", {"method": "jensen2001"}), ("ward", {"lwa": 1e-3}), "display")),
]


def render(case: Case) -> np.ndarray:
    """Run a case: display code values (H, W, 3) float32."""
    from nightpipe.graph import chain_graph

    xyzv, fov = case.make()
    return chain_graph(case.stages, name=case.name).run(xyzv, fov_deg=fov).output


def write_ref(path: Path, rgb: np.ndarray) -> None:
    import OpenImageIO as oiio

    path.parent.mkdir(parents=True, exist_ok=True)
    spec = oiio.ImageSpec(rgb.shape[1], rgb.shape[0], 3, oiio.HALF)
    spec.attribute("compression", "zip")
    buf = oiio.ImageBuf(spec)
    buf.set_pixels(oiio.ROI(), np.ascontiguousarray(rgb, np.float32))
    if not buf.write(str(path)):
        raise RuntimeError(f"cannot write {path}: {buf.geterror()}")


def compare(case: Case, rgb: np.ndarray):
    """Compare with the reference; returns (ok, message). Writes result and diff to failed/ on failure."""
    import OpenImageIO as oiio

    ref_path = REF_DIR / f"{case.name}.exr"
    ref = oiio.ImageBuf(str(ref_path))
    if ref.has_error or not ref_path.exists():
        return False, f"missing reference {ref_path}: run `make golden`"
    # The result goes through half precision like the reference does.
    got = oiio.ImageBuf(oiio.ImageSpec(rgb.shape[1], rgb.shape[0], 3, oiio.FLOAT))
    got.set_pixels(oiio.ROI(), np.ascontiguousarray(rgb.astype(np.float16).astype(np.float32)))
    res = oiio.ImageBufAlgo.compare(got, ref, FAIL_THRESHOLD, FAIL_THRESHOLD)
    n = rgb.shape[0] * rgb.shape[1]
    pct = 100.0 * res.nfail / n
    ok = (res.maxerror <= HARD_FAIL) and (pct <= FAIL_PERCENT)
    msg = (f"{case.name}: max error {res.maxerror:.5f} at {res.maxx},{res.maxy}; "
           f"{res.nfail} px ({pct:.2f} %) above {FAIL_THRESHOLD}")
    if not ok:
        FAILED_DIR.mkdir(exist_ok=True)
        write_ref(FAILED_DIR / f"{case.name}.exr", rgb)
        diff = oiio.ImageBufAlgo.absdiff(got, ref)
        diff = oiio.ImageBufAlgo.mul(diff, 20.0)
        diff.write(str(FAILED_DIR / f"{case.name}.diff.exr"))
    return ok, msg
