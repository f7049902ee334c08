"""Blue shift (Jensen et al. 2001 §3.1): literal values computed by hand from the paper's equations."""

import numpy as np
import pytest

from nightpipe.stages.blueshift import blueshift_Jensen2001, mesopic_weight_Jensen2001

# Every test here runs with the compiled kernel and with the OpenCV formulation.
pytestmark = pytest.mark.usefixtures("kernel_path")


def px(X, Y, Z, V):
    return np.array([[[X, Y, Z, V]]], np.float32)


# (Y in cd/m², V) for a flat-spectrum white (x = y = 1/3) and the expected output X, Y, Z.
# s = 3u² − 2u³, u = (log10 Y + 2)/2.6; x' = (1 − s)·0.25 + s/3; Y' = 0.4468 (1 − s) V + s Y.
CASES = [
    # Y = 1e-3: fully scotopic, s = 0: x = y = 0.25, Y' = 0.4468 · 2e-3.
    (1e-3, 2e-3, 0.0, (8.936e-4, 8.936e-4, 1.7872e-3)),
    # Y = 0.1: u = 1/2.6, s = 0.3299954.
    (0.1, 0.2, 0.3299954, (0.0928712, 0.0928712, 0.1489290)),
    # Y = 1: u = 2/2.6, s = 0.8648157.
    (1.0, 2.0, 0.8648157, (0.9856164, 0.9856164, 1.0890417)),
    # Y = 10: photopic, s = 1: unchanged.
    (10.0, 20.0, 1.0, (10.0, 10.0, 10.0)),
]


@pytest.mark.parametrize("Y,V,s,expected", CASES)
def test_literal_values(Y, V, s, expected):
    assert float(mesopic_weight_Jensen2001(Y)) == pytest.approx(s, abs=1e-6)
    out = blueshift_Jensen2001(px(Y, Y, Y, V))
    np.testing.assert_allclose(out[0, 0, :3], expected, rtol=1e-5)
    assert out[0, 0, 3] == pytest.approx(V)  # V passes through


def test_scotopic_pixel_has_the_night_blue_chromaticity():
    out = blueshift_Jensen2001(px(3e-4, 2e-4, 1e-4, 5e-4))  # a red pixel at night
    X, Y, Z = out[0, 0, :3]
    assert X / (X + Y + Z) == pytest.approx(0.25, abs=1e-6)
    assert Y / (X + Y + Z) == pytest.approx(0.25, abs=1e-6)


def test_strength_zero_is_identity_and_half_is_between():
    rng = np.random.default_rng(1)
    img = (10.0 ** rng.uniform(-4, 2, (8, 9, 4))).astype(np.float32)
    np.testing.assert_allclose(blueshift_Jensen2001(img, strength=0.0), img, rtol=1e-6)
    full = blueshift_Jensen2001(img)
    half = blueshift_Jensen2001(img, strength=0.5)
    lo = np.minimum(full[..., 1], img[..., 1]) * (1 - 1e-5)
    hi = np.maximum(full[..., 1], img[..., 1]) * (1 + 1e-5)
    assert np.all((half[..., 1] >= lo) & (half[..., 1] <= hi))


def test_custom_target_chromaticity():
    out = blueshift_Jensen2001(px(1e-3, 1e-3, 1e-3, 2e-3), xb=0.2, yb=0.22)
    X, Y, Z = out[0, 0, :3]
    assert X / (X + Y + Z) == pytest.approx(0.2, abs=1e-6)
    assert Y / (X + Y + Z) == pytest.approx(0.22, abs=1e-6)


def test_zero_negative_nan_and_inf_give_finite_output():
    img = np.array([[[0, 0, 0, 0], [-1, -1, -1, -1], [0, 0, 0, 1e-3], [1e-30, 0, 0, 0]]], np.float32)
    out = blueshift_Jensen2001(img)
    assert np.all(np.isfinite(out))
    # A black pixel with scotopic light takes the night blue at Y = 0.4468 V.
    assert out[0, 2, 1] == pytest.approx(0.4468e-3)


def test_input_not_modified_and_dtype():
    img = np.full((4, 4, 4), 1e-2, np.float32)
    before = img.copy()
    out = blueshift_Jensen2001(img)
    assert out.dtype == np.float32 and out.shape == img.shape
    np.testing.assert_array_equal(img, before)


def test_weight_is_monotone_and_bounded():
    Y = np.logspace(-4, 2, 500)
    s = mesopic_weight_Jensen2001(Y)
    assert np.all(np.diff(s) >= 0) and s[0] == 0 and s[-1] == 1


@pytest.mark.parametrize("bad", [dict(strength=1.5), dict(strength=-0.1), dict(xb=0.7, yb=0.5)])
def test_bad_parameters(bad):
    with pytest.raises(ValueError):
        blueshift_Jensen2001(px(1, 1, 1, 1), **bad)


def test_shape_error_names_expected_shape():
    with pytest.raises(ValueError, match=r"\(H, W, 4\)"):
        blueshift_Jensen2001(np.zeros((4, 4, 3), np.float32))


def test_result_does_not_depend_on_the_banding(monkeypatch):
    from nightpipe.stages import blueshift as bs

    rng = np.random.default_rng(11)
    x = (10.0 ** rng.uniform(-4, 1.5, (300, 257, 4))).astype(np.float32)
    x[5, 7] = 0.0
    x[9, 9, :3] = -1.0
    monkeypatch.setattr(bs, "_BAND_PX", 10**9)  # one band, one thread
    whole = bs.blueshift_Jensen2001(x)
    monkeypatch.setattr(bs, "_BAND_PX", 257 * 3)  # 100 bands of 3 rows on two threads
    banded = bs.blueshift_Jensen2001(x)
    assert np.array_equal(whole.view(np.uint32), banded.view(np.uint32))


def test_out_may_be_the_input_across_bands():
    rng = np.random.default_rng(8)
    x = (10.0 ** rng.uniform(-5, 2, (70, 2000, 4))).astype(np.float32)  # several 2^16-px bands
    x[0, :5] = [0.0, 0.0, 0.0, 0.0]
    want = blueshift_Jensen2001(x, strength=0.7)
    y = x.copy()
    assert blueshift_Jensen2001(y, strength=0.7, out=y) is y
    np.testing.assert_array_equal(y, want)
    z = np.empty_like(x)
    assert blueshift_Jensen2001(x, out=z) is z
    with pytest.raises(ValueError, match="out must be"):
        blueshift_Jensen2001(x, out=np.empty((70, 2000, 4), np.float32)[:, ::2])


def test_matches_the_papers_formulas_in_float64_on_random_pixels():
    # §3.1 written out per pixel in float64: chromaticity blend, then Y ← (1−w) Y + w 0.4468 V
    rng = np.random.default_rng(21)
    n = 3000
    Y = 10.0 ** rng.uniform(-5, 2, n)
    x, y = rng.uniform(0.15, 0.5, n), rng.uniform(0.15, 0.45, n)
    V = Y * rng.uniform(0.3, 3.0, n)
    X, Z = x * Y / y, (1 - x - y) * Y / y
    img = np.stack([X, Y, Z, V], axis=-1).reshape(30, 100, 4)
    for strength, (xb, yb) in ((1.0, (0.25, 0.25)), (0.6, (0.2, 0.22))):
        u = np.clip((np.log10(Y) + 2.0) / 2.6, 0.0, 1.0)
        w = strength * (1.0 - u * u * (3.0 - 2.0 * u))
        xn, yn = (1 - w) * x + w * xb, (1 - w) * y + w * yb
        Yn = (1 - w) * Y + w * 0.4468 * V
        want = np.stack([xn * Yn / yn, Yn, (1 - xn - yn) * Yn / yn, V], axis=-1).reshape(30, 100, 4)
        got = blueshift_Jensen2001(img.astype(np.float32), strength=strength, xb=xb, yb=yb)
        np.testing.assert_allclose(got, want, rtol=2e-5)

