"""Tests for nightpipe.stages.detail: loss of detail (Jensen et al. 2001 §3.2) and its edge-stopping
variant, the fast spatially varying blur and its brute-force reference.

Acceptance figures from the issue are literal thresholds: on the validation image at 1e-3 cd/m²,
20° over 512 px, a 4 cpd grating of 20 % modulation keeps ≤ 10 % of its contrast and a 10:1 step's
10-90 % width stays ≤ 1.5 px (edge-stopping). Hand-computed values carry their recipe.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from nightpipe.stages import detail as D
from nightpipe.stages._common import pixels_per_degree
from nightpipe.stages.blueshift import mesopic_weight_Jensen2001

FOV_DEG = 20.0  # over 512 px: 25.34 px/degree at the centre
WIDTH_PX = 512


def measure(img: np.ndarray) -> tuple[float, float]:
    """(grating contrast, edge 10-90 % width px) of a grating_step_image (or its blurred version).

    Grating: rows 8..39 (at least 24 px from the step below it), a window of whole periods from
    column 64. Edge: rows 80..111, columns width/2 ± 40.
    """
    period = pixels_per_degree(WIDTH_PX, FOV_DEG) / D.ACUITY_GRATING_CPD
    n_periods = int((WIDTH_PX - 128) / period)
    length = int(round(n_periods * period))
    grating = img[8:40, 64 : 64 + length, 1].astype(np.float64).mean(axis=0)
    edge = img[80:112, WIDTH_PX // 2 - 40 : WIDTH_PX // 2 + 40, 1].astype(np.float64).mean(axis=0)
    return D.grating_contrast(grating, period), D.edge_width_10_90_px(edge)


def small_scene(h: int = 64, w: int = 64, *, edges: bool = True, seed: int = 5) -> np.ndarray:
    """Night texture at 1e-3 cd/m² (log-normal, 20 %, σ = 1.5 px correlation) with a 10:1 rectangle,
    a 4:1 dark disk and a thin 3:1 line; X, Z, V proportional to Y."""
    rng = np.random.default_rng(seed)
    x = np.arange(w)[None, :] + 0.0
    y = np.arange(h)[:, None] + 0.0
    tex = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 1.5)
    Y = 1e-3 * np.exp(0.2 * tex / tex.std()) * np.ones((h, w))
    if edges:
        Y = np.where((x > 34) & (y > 14) & (y < 50), 10.0 * Y, Y)
        Y = np.where(np.hypot(x - 16, y - 46) < 9, 0.25 * Y, Y)
        Y = np.where(np.abs(y - 0.5 * x - 5) < 0.8, 3.0 * Y, Y)
    return np.stack([0.95 * Y, Y, 1.09 * Y, 2.3 * Y], axis=-1).astype(np.float32)


@pytest.fixture(scope="module")
def pattern() -> np.ndarray:
    return D.grating_step_image(width_px=WIDTH_PX, fov_deg=FOV_DEG)


# --- calibration ----------------------------------------------------------------------------------


def test_sigma0_is_the_grating_calibration():
    # sqrt(ln 50) / (π √2 · 4) = 1.977883 / 17.771532 = 0.111296°
    assert D.SIGMA0_DEG == pytest.approx(0.111296, abs=1e-6)
    assert D.sigma0_deg_for_grating(4.0, 0.02) == pytest.approx(D.SIGMA0_DEG, rel=1e-12)
    assert D.gaussian_mtf(D.SIGMA0_DEG, 4.0) == pytest.approx(0.02, rel=1e-9)
    with pytest.raises(ValueError):
        D.sigma0_deg_for_grating(4.0, 1.5)


def test_scotopic_factor_matches_the_blueshift_s_curve():
    Y = np.logspace(-3, 1, 401).astype(np.float32)[None, :]
    ours = D._scotopic_factor(np.log(Y), D._Workspace())
    theirs = 1.0 - mesopic_weight_Jensen2001(Y)
    np.testing.assert_allclose(ours, theirs, atol=2e-6)


def test_sigma_map_values(pattern):
    ppd = pixels_per_degree(WIDTH_PX, FOV_DEG)
    assert ppd == pytest.approx(25.3398, abs=1e-3)  # 256 / tan(10°) · π/180
    flat = np.full((32, WIDTH_PX, 4), 1e-3, dtype=np.float32)
    sigma = D.detail_sigma_Jensen2001(flat, fov_deg=FOV_DEG)
    # flat scotopic field: g = 0, s = 0, σ = σ0 · ppd = 0.111296 · 25.3398 = 2.8202 px
    np.testing.assert_allclose(sigma, 2.8202, atol=2e-3)
    half = D.detail_sigma_Jensen2001(flat, fov_deg=FOV_DEG, strength=0.5)
    np.testing.assert_allclose(half, 0.5 * sigma, rtol=1e-6)
    # on the 10:1 step, g ≥ g_strong: no blur at all
    g = D.log_luminance_gradient(pattern, fov_deg=FOV_DEG)
    s_j = D.detail_sigma_Jensen2001(pattern, fov_deg=FOV_DEG)
    assert g[96, WIDTH_PX // 2 - 1] > D.G_STRONG_DECADES_PER_DEG
    assert np.all(s_j[g >= D.G_STRONG_DECADES_PER_DEG] == 0.0)


def test_edgestopping_sigma_is_held_below_distance_to_edge(pattern):
    s_j = D.detail_sigma_Jensen2001(pattern, fov_deg=FOV_DEG)
    s_e = D.detail_sigma_edgestopping(pattern, fov_deg=FOV_DEG)
    assert np.all(s_e <= s_j + 1e-6)
    edge = D.log_luminance_gradient(pattern, fov_deg=FOV_DEG) >= D.G_STRONG_DECADES_PER_DEG
    cols = np.flatnonzero(edge[96])
    assert cols.size > 0
    x = np.arange(WIDTH_PX)
    dist = np.min(np.abs(x[:, None] - cols[None, :]), axis=1)  # row 96: nearest edge is in-row
    assert np.all(s_e[96] <= dist / D.EDGE_CLEARANCE_SIGMAS + 1e-5)
    assert s_e[96, WIDTH_PX // 2 + 40] == pytest.approx(s_j[96, WIDTH_PX // 2 + 40], rel=1e-6)


# --- the acceptance figures ---------------------------------------------------------------


def test_validation_pattern_is_as_specified(pattern):
    assert pattern.shape == (128, WIDTH_PX, 4)
    assert float(pattern[64:, :8, 1].mean()) == pytest.approx(1e-3, rel=1e-6)
    contrast, width = measure(pattern)
    assert contrast == pytest.approx(0.2, abs=2e-3)
    assert width == pytest.approx(0.8, abs=1e-6)  # a sampled 1 → 10 step: 0.1 → 0.9 of a pixel


def test_edge_stopping_removes_the_grating_and_keeps_the_edge(pattern):
    contrast, width = measure(D.detail_edgestopping(pattern, fov_deg=FOV_DEG))
    assert contrast / 0.2 <= 0.10
    assert width <= 1.5


def test_jensen2001_removes_the_grating_but_smears_the_edge(pattern):
    contrast, width = measure(D.detail_Jensen2001(pattern, fov_deg=FOV_DEG))
    _, width_es = measure(D.detail_edgestopping(pattern, fov_deg=FOV_DEG))
    assert contrast / 0.2 <= 0.10
    assert width > 1.5  # the paper's own limit, which the edge-stopping method removes
    assert width > width_es


def test_half_resolution_distance_is_a_lower_bound(monkeypatch, pattern):
    # large frames take the distance to edges on 2×2 blocks; it must never exceed the true one
    monkeypatch.setattr(D, "_HALF_RES_DISTANCE_PX", 0)
    rng = np.random.default_rng(0)
    mask = np.where(rng.random((201, 300)) < 0.002, 0, 255).astype(np.uint8)
    exact = cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    est = D._distance_to_edges(mask, D._Workspace())
    assert est.shape == exact.shape
    assert np.all(est <= exact + 1e-4)
    assert est.mean() > 0.8 * exact.mean()
    contrast, width = measure(D.detail_edgestopping(pattern, fov_deg=FOV_DEG))
    assert contrast / 0.2 <= 0.10
    assert width <= 1.5


def test_dispatcher_defaults_to_edge_stopping(pattern):
    np.testing.assert_array_equal(
        D.detail(pattern, fov_deg=FOV_DEG), D.detail_edgestopping(pattern, fov_deg=FOV_DEG)
    )
    np.testing.assert_array_equal(
        D.detail(pattern, method="jensen2001", fov_deg=FOV_DEG, strength=0.5),
        D.detail_Jensen2001(pattern, fov_deg=FOV_DEG, strength=0.5),
    )


# --- the brute-force reference --------------------------------------------------------------------


def test_reference_constant_sigma_is_opencv_gaussian():
    rng = np.random.default_rng(1)
    img = rng.random((40, 50, 4), dtype=np.float32) + 0.5
    sigma = 2.0
    radius = math.ceil(3.5 * sigma)  # the module's truncation
    k = cv2.getGaussianKernel(2 * radius + 1, sigma, cv2.CV_64F)
    expected = cv2.sepFilter2D(img.astype(np.float64), -1, k, k, borderType=cv2.BORDER_REFLECT)
    got = D.blur_variable_gaussian_reference(img, np.full((40, 50), sigma, np.float32))
    np.testing.assert_allclose(got, expected, rtol=2e-6)


def test_reference_impulse_below_one_level_literal():
    # σ = 0.5 px: identity blended with the √2 px Gaussian (radius ceil(3.5·√2) = 5), weight
    # σ²/2 = 0.125. 1-D centre tap of that Gaussian: 1 / (1 + 2 Σ_{j=1..5} e^(−j²/4))
    # = 1 / 3.544662 = 0.282114, so the centre keeps 0.875 + 0.125 · 0.282114² = 0.884949.
    img = np.zeros((15, 15, 4), dtype=np.float32)
    img[7, 7] = 1.0
    out = D.blur_variable_gaussian_reference(img, np.full((15, 15), 0.5, np.float32))
    assert out[7, 7, 0] == pytest.approx(0.884949, abs=2e-6)
    assert out[..., 2].sum() == pytest.approx(1.0, abs=1e-6)
    # the fast blur represents this family exactly
    fast = D.blur_variable_gaussian(img, np.full((15, 15), 0.5, np.float32))
    np.testing.assert_allclose(fast, out, atol=1e-6)


@pytest.mark.parametrize("method", ["jensen2001", "edge-stopping"])
def test_fast_blur_matches_brute_force(method):
    img = small_scene()
    sigma_fn = {
        "jensen2001": D.detail_sigma_Jensen2001,
        "edge-stopping": D.detail_sigma_edgestopping,
    }
    fov = FOV_DEG * 64 / WIDTH_PX  # same pixels per degree as the validation image
    sigma = sigma_fn[method](img, fov_deg=fov)
    assert 2.5 < float(sigma.max()) < 3.0
    ref = D.blur_variable_gaussian_reference(img, sigma)
    fine = D.blur_variable_gaussian(img, sigma, level_ratio=2**0.25)
    default = D.blur_variable_gaussian(img, sigma)
    rel_fine = np.abs(fine - ref) / np.abs(ref)
    rel_default = np.abs(default - ref) / np.abs(ref)
    # measured: fine 0.64 % / 0.82 %, default 1.6 % / 2.6 % (largest beside the 10:1 rectangle)
    assert rel_fine.max() <= 0.01
    assert rel_default.max() <= 0.03
    assert np.abs(default - ref).max() <= 0.01 * np.abs(ref).max()
    assert rel_fine.max() < rel_default.max()


# --- properties of the stage ----------------------------------------------------------------------


@pytest.mark.parametrize("fn", [D.detail_Jensen2001, D.detail_edgestopping])
def test_energy_is_conserved(fn):
    img = small_scene(96, 128)
    for fov in (FOV_DEG * 128 / WIDTH_PX, FOV_DEG * 128 / WIDTH_PX / 3):  # σ0 2.8 px and 8.5 px
        out = fn(img, fov_deg=fov)
        total = out.astype(np.float64).sum(axis=(0, 1)) / img.astype(np.float64).sum(axis=(0, 1))
        np.testing.assert_allclose(total, 1.0, atol=1e-4)  # borders reflect energy back
        framed = img.copy()
        framed[:24], framed[-24:], framed[:, :24], framed[:, -24:] = 0, 0, 0, 0
        out = fn(framed, fov_deg=fov)
        expected = framed.astype(np.float64).sum()
        assert out.astype(np.float64).sum() == pytest.approx(expected, rel=1e-5)
        assert not np.array_equal(out, framed)  # it did blur


def test_all_channels_get_the_same_kernel():
    img = small_scene()
    out = D.detail(img, fov_deg=FOV_DEG * 64 / WIDTH_PX)
    for c, factor in ((0, 0.95), (2, 1.09), (3, 2.3)):
        np.testing.assert_allclose(out[..., c], factor * out[..., 1], rtol=1e-5)


@pytest.mark.parametrize("method", ["jensen2001", "edge-stopping"])
def test_photopic_image_passes_through(method):
    img = small_scene() * np.float32(5e4)  # 50 cd/m² and up: s = 1 everywhere
    out = D.detail(img, method=method, fov_deg=10.0)
    np.testing.assert_array_equal(out, img)
    assert out is not img


def test_strength_zero_is_the_identity(pattern):
    np.testing.assert_array_equal(D.detail(pattern, fov_deg=FOV_DEG, strength=0.0), pattern)


def test_mesopic_pixels_are_blurred_less(pattern):
    bright = pattern * np.float32(300.0)  # 0.3 cd/m²: s ≈ 0.5
    c_dark, _ = measure(D.detail(pattern, fov_deg=FOV_DEG))
    c_bright, _ = measure(D.detail(bright, fov_deg=FOV_DEG))
    assert c_bright > 2 * c_dark


def test_zero_negative_and_nan_pixels():
    zeros = np.zeros((48, 64, 4), dtype=np.float32)
    out = D.detail(zeros, fov_deg=10.0)
    assert np.isfinite(out).all() and np.all(out == 0.0)
    img = small_scene(48, 64)
    img[10:20, 10:20] = 0.0
    img[30:34, 40:50] *= -1.0
    out = D.detail(img, fov_deg=10.0)
    assert np.isfinite(out).all()
    img[5, 7, 2] = np.nan
    img[40, 50, 0] = np.inf
    out = D.detail(img, fov_deg=10.0)
    assert np.isnan(out[5, 7, 2]) and np.isinf(out[40, 50, 0])  # passed through, not spread
    assert np.isfinite(out).all(axis=2).sum() == 48 * 64 - 2


def test_input_is_not_modified(pattern):
    before = pattern.copy()
    sigma = D.detail_sigma_edgestopping(pattern, fov_deg=FOV_DEG)
    sigma_before = sigma.copy()
    D.detail(pattern, fov_deg=FOV_DEG)
    D.blur_variable_gaussian(pattern, sigma)
    np.testing.assert_array_equal(pattern, before)
    np.testing.assert_array_equal(sigma, sigma_before)


def test_strips_give_the_same_result(monkeypatch):
    img = small_scene(150, 200)
    fov = 6.0  # σ0 ≈ 11 px: three pyramid resolutions
    sigma = D.detail_sigma_edgestopping(img, fov_deg=fov)
    whole = D.blur_variable_gaussian(img, sigma)
    monkeypatch.setattr(D, "_STRIP_BYTES", 16 * 200 * 40)  # the 64-row minimum strips
    assert len(list(D._strips(150, 200, 8))) >= 3
    np.testing.assert_allclose(D.detail_sigma_edgestopping(img, fov_deg=fov), sigma, atol=1e-6)
    np.testing.assert_array_equal(D.blur_variable_gaussian(img, sigma), whole)


# --- errors ---------------------------------------------------------------------------------------


def test_shape_errors():
    with pytest.raises(ValueError, match=r"\(H, W, 4\)"):
        D.detail(np.zeros((8, 8), np.float32), fov_deg=10.0)
    with pytest.raises(ValueError, match=r"\(H, W, 4\)"):
        D.detail_Jensen2001(np.zeros((8, 8, 3), np.float32), fov_deg=10.0)
    img = np.zeros((8, 9, 4), np.float32)
    with pytest.raises(ValueError, match="sigma_px must have shape"):
        D.blur_variable_gaussian(img, np.zeros((9, 8), np.float32))
    with pytest.raises(ValueError, match="finite and >= 0"):
        D.blur_variable_gaussian(img, np.full((8, 9), -1.0, np.float32))
    with pytest.raises(ValueError, match="finite and >= 0"):
        D.blur_variable_gaussian_reference(img, np.full((8, 9), np.nan, np.float32))
    with pytest.raises(ValueError, match="level_ratio"):
        D.blur_variable_gaussian(img, np.zeros((8, 9), np.float32), level_ratio=1.0)


def test_method_and_parameter_errors(pattern):
    with pytest.raises(ValueError, match="edge-stopping, jensen2001"):
        D.detail(pattern, method="gaussian", fov_deg=FOV_DEG)
    with pytest.raises(ValueError, match="no parameter edge_clearance_sigmas"):
        D.detail(pattern, method="jensen2001", fov_deg=FOV_DEG, edge_clearance_sigmas=2.0)
    bad = [
        dict(fov_deg=0.0),
        dict(fov_deg=180.0),
        dict(fov_deg=float("nan")),
        dict(fov_deg=FOV_DEG, strength=1.5),
        dict(fov_deg=FOV_DEG, strength=-0.1),
        dict(fov_deg=FOV_DEG, sigma0_deg=-0.1),
        dict(fov_deg=FOV_DEG, g_strong_decades_per_deg=0.0),
        dict(fov_deg=FOV_DEG, edge_clearance_sigmas=0.0),
        dict(fov_deg="wide"),
    ]
    for kwargs in bad:
        with pytest.raises(ValueError, match="detail: "):
            D.detail(pattern, **kwargs)


def test_measurement_helpers_literal():
    assert D.edge_width_10_90_px([1.0] * 20 + [10.0] * 20) == pytest.approx(0.8, abs=1e-12)
    # a linear ramp 1 → 10 over 9 px: 10 % at 0.9 px, 90 % at 8.1 px
    ramp = [1.0] * 20 + list(np.linspace(1.0, 10.0, 10)) + [10.0] * 20
    assert D.edge_width_10_90_px(ramp) == pytest.approx(7.2, abs=1e-9)
    x = np.arange(60)
    assert D.grating_contrast(5.0 + np.sin(2 * np.pi * x / 6.0), 6.0) == pytest.approx(0.2)
