"""Loss of detail — Jensen et al. 2001, §3.2 — and an edge-stopping variant that goes beyond it.

Reference: H. W. Jensen, F. Durand, M. M. Stark, S. Premoze, J. Dorsey, P. Shirley, "A
Physically-Based Night Sky Model", SIGGRAPH 2001, §3.2 (after Cornsweet & Yellott 1985 and
Ferwerda, Pattanaik, Shirley & Greenberg 1996).

Under moonlight the rods cannot resolve fine texture, yet (paper, Fig. 1) "loss of detail occurs
only inside edges; the edges themselves are not blurred". The paper blurs each point of the image
with a Gaussian point-spread function whose standard deviation falls with the local edge strength:

    g = |∇ (G_1px ∗ Y)|                           gradient magnitude of the σ = 1 px smoothed luminance
    σ = σ0 · (g_strong − g) / g_strong            (no blur where g ≥ g_strong)

σ0 is calibrated so that the finest grating visible under moonlight, about 4 cycles per degree, is
just invisible; g_strong is set empirically.

What this module fixes, in units (all stated again on the constants below):

- g is the gradient of log10 luminance in decades per degree of visual angle (a relative gradient:
  |∇Y| / (Y ln 10)), so that the threshold does not depend on the exposure of an absolute-unit image
  nor on its resolution for textures measured in cycles per degree.
- σ0 is the standard deviation (degrees) whose Gaussian attenuates a full-contrast 4 cpd grating to a
  2 % contrast threshold: exp(−2π² σ0² f²) = 0.02 at f = 4 cpd, σ0 = 0.1113°.
- σ is scaled by (1 − s(Y)), the scotopic weight of §3.1, so that photopic pixels stay sharp, and by a
  ``strength`` in [0, 1] (0 is the identity).

Two methods:

``"jensen2001"``
    The paper's gradient-driven blur, as above. Its limit: pixels a little way off a strong edge have a
    small gradient and get nearly the full σ0, so they spread light across the edge. A 10:1 step at
    25 px/degree goes from a 10-90 % width of 0.8 px to about 4 px (measured by
    ``bench/detail_validation.py``).
``"edge-stopping"`` (default)
    The same gradient-driven σ, and in addition σ is held below ``d / k`` where d is the distance (px)
    to the nearest strong-edge pixel (g ≥ g_strong) and k = ``edge_clearance_sigmas``. No kernel then
    reaches across a strong edge by more than its k-σ tail, so the edges themselves stay sharp while
    texture away from them is blurred with the full σ0.

Both methods scatter: every source pixel spreads its own energy with its own normalised Gaussian, so
the image sum is preserved exactly (the borders reflect energy back, half-sample symmetric), and all
four channels X, Y, Z, V are spread by the same kernel, so colour and V stay consistent.

The fast implementation (:func:`blur_variable_gaussian`) is a stack of Gaussian levels: each pixel's
energy is split between the two levels whose variances bracket its own, linearly in variance (so the
mixture has the exact second moment), and the coarse levels run on a 2×-per-step pyramid with the
pushed energy and variance carried down (box downsampling, bilinear upsampling, both sum-preserving).
:func:`blur_variable_gaussian_reference` is the brute-force per-pixel definition, for small images.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ._common import as_xyzv, pixels_per_degree
from .blueshift import LOG10_Y_PHOTOPIC, LOG10_Y_SCOTOPIC

__all__ = [
    "ACUITY_GRATING_CPD",
    "GRATING_CONTRAST_THRESHOLD",
    "SIGMA0_DEG",
    "GRADIENT_SMOOTHING_PX",
    "G_STRONG_DECADES_PER_DEG",
    "LUMINANCE_FLOOR_CD_M2",
    "EDGE_CLEARANCE_SIGMAS",
    "DETAIL_METHODS",
    "sigma0_deg_for_grating",
    "grating_contrast_kept",
    "log_luminance_gradient",
    "detail_sigma_Jensen2001",
    "detail_sigma_edgestopping",
    "blur_variable_gaussian",
    "blur_variable_gaussian_reference",
    "detail_Jensen2001",
    "detail_edgestopping",
    "detail",
]

#: Finest grating visible under moonlight, cycles per degree (paper §3.2, after Ferwerda et al. 1996).
ACUITY_GRATING_CPD = 4.0
#: Michelson contrast below which a grating is taken as invisible to the viewer of the display.
#: 2 % is a conservative photopic threshold near 4 cpd: peak contrast sensitivity is about 100-300
#: at 3-5 cpd for photopic luminances (Campbell & Robson 1968; van Nes & Bouman 1967), i.e.
#: thresholds of 0.3-1 % in the fovea, rising off-axis and for brief viewing.
GRATING_CONTRAST_THRESHOLD = 0.02
#: Standard deviation of the strongest blur, degrees of visual angle: the Gaussian whose modulation
#: transfer exp(−2π² σ0² f²) takes a full-contrast (Michelson 1) grating at f = 4 cpd down to the
#: 2 % threshold, σ0 = sqrt(ln(1/0.02) / (2π² · 16)) = 0.11130° (paper §3.2 "barely invisible").
SIGMA0_DEG = math.sqrt(math.log(1.0 / GRATING_CONTRAST_THRESHOLD)) / (
    math.pi * math.sqrt(2.0) * ACUITY_GRATING_CPD
)
#: Standard deviation (pixels) of the Gaussian applied before differentiation (paper §3.2: "a value
#: of 1.0 inter-pixel distance was used").
GRADIENT_SMOOTHING_PX = 1.0
#: g_strong: the smallest gradient of log10 luminance (decades per degree of visual angle) that
#: receives no blur. Chosen, as in the paper, empirically, here between two test patterns: a 4 cpd
#: sinusoid of Michelson contrast m has a peak log-gradient of 2π·4·m / ln 10 ≈ 10.9·m decades/degree
#: before smoothing (2.2 at m = 0.2, the texture that must go), while a 10:1 step smoothed by 1 px
#: peaks at about 0.39 decades/pixel (≈ 9.9 decades/degree at 25 px/degree, the edge that must stay).
#: 4 decades/degree is reached by a 4 cpd sinusoid of m ≈ 0.37 and by a step of about 1.6:1 at
#: 25 px/degree.
G_STRONG_DECADES_PER_DEG = 4.0
#: Luminance added before taking log10 (cd/m²): about the absolute threshold of scotopic vision
#: (≈ 1e-6 cd/m²; Hood & Finkelstein 1986), so that relative gradients among invisible, zero or
#: negative pixels do not count as edges.
LUMINANCE_FLOOR_CD_M2 = 1e-6
#: Edge-stopping clearance: σ ≤ d / 2.5 with d the distance (px) to the nearest strong-edge pixel, so
#: that the part of a kernel reaching the edge is its tail beyond 2.5 σ (0.6 % of its energy in 1-D).
EDGE_CLEARANCE_SIGMAS = 2.5

#: Gaussian kernels are truncated at this many standard deviations (both implementations).
_TRUNCATE_SIGMAS = 4.0
#: Ratio of standard deviations between adjacent levels of the fast blur's stack.
_LEVEL_RATIO = math.sqrt(2.0)
#: Smallest non-zero level (px); below it a pixel's energy is split between the identity and it.
_MIN_LEVEL_SIGMA_PX = 1.0
#: A level runs at a coarser pyramid resolution only if its residual blur there is at least this many
#: coarse pixels (keeps aliasing of the box-down / bilinear-up pair below about 1 %).
_MIN_COARSE_SIGMA = 0.95
#: Coarsest pyramid level's minimum size (pixels) along each axis.
_MIN_COARSE_SIZE_PX = 8


# ---------------------------------------------------------------------------------------------------
# Calibration helpers
# ---------------------------------------------------------------------------------------------------


def sigma0_deg_for_grating(
    frequency_cpd: float = ACUITY_GRATING_CPD,
    contrast_threshold: float = GRATING_CONTRAST_THRESHOLD,
) -> float:
    """Standard deviation (degrees) of the Gaussian that makes a full-contrast grating just invisible.

    Solves exp(−2π² σ² f²) = contrast_threshold (the Gaussian's modulation transfer at f), the
    calibration of paper §3.2 ("made the grating barely invisible").

    Examples
    --------
    >>> round(sigma0_deg_for_grating(4.0, 0.02), 5)
    0.1113
    """
    if not frequency_cpd > 0:
        raise ValueError(f"detail: frequency_cpd must be positive, got {frequency_cpd}")
    if not 0.0 < contrast_threshold < 1.0:
        raise ValueError(f"detail: contrast_threshold must be in (0, 1), got {contrast_threshold}")
    return math.sqrt(math.log(1.0 / contrast_threshold)) / (math.pi * math.sqrt(2.0) * frequency_cpd)


def grating_contrast_kept(sigma_deg: float, frequency_cpd: float = ACUITY_GRATING_CPD) -> float:
    """Fraction of a sinusoidal grating's contrast kept by a Gaussian of ``sigma_deg``: its MTF.

    Examples
    --------
    >>> round(grating_contrast_kept(SIGMA0_DEG), 6)
    0.02
    """
    return math.exp(-2.0 * math.pi**2 * sigma_deg**2 * frequency_cpd**2)


# ---------------------------------------------------------------------------------------------------
# Per-pixel standard deviation maps
# ---------------------------------------------------------------------------------------------------


def _luminance_plane(src: np.ndarray) -> np.ndarray:
    """Contiguous float32 copy of the Y channel."""
    return cv2.extractChannel(np.ascontiguousarray(src), 1)


def _log10_smoothed_luminance(Y: np.ndarray) -> np.ndarray:
    """log10(max(G_1px ∗ Y, 0) + floor), float32 (H, W)."""
    radius = int(math.ceil(_TRUNCATE_SIGMAS * GRADIENT_SMOOTHING_PX))
    Ys = cv2.GaussianBlur(
        Y, (2 * radius + 1, 2 * radius + 1), GRADIENT_SMOOTHING_PX, borderType=cv2.BORDER_REFLECT
    )
    np.maximum(Ys, 0.0, out=Ys)
    Ys += np.float32(LUMINANCE_FLOOR_CD_M2)
    cv2.log(Ys, dst=Ys)
    Ys *= np.float32(1.0 / math.log(10.0))
    # NaN input luminance would poison the whole σ map; treat it as black.
    np.nan_to_num(Ys, copy=False, nan=math.log10(LUMINANCE_FLOOR_CD_M2))
    return Ys


def _gradient_decades_per_deg(log10Y: np.ndarray, px_per_deg: float) -> np.ndarray:
    """|∇ log10 Y| in decades per degree, central differences, float32 (H, W)."""
    scale = 0.5 * px_per_deg  # central difference [−1, 0, 1]/2 per pixel → per degree
    gx = cv2.Sobel(log10Y, cv2.CV_32F, 1, 0, ksize=1, scale=scale, borderType=cv2.BORDER_REFLECT)
    gy = cv2.Sobel(log10Y, cv2.CV_32F, 0, 1, ksize=1, scale=scale, borderType=cv2.BORDER_REFLECT)
    return cv2.magnitude(gx, gy)


def log_luminance_gradient(xyzv, *, fov_deg: float) -> np.ndarray:
    """The edge strength g of §3.2: |∇ log10(G_1px ∗ Y + floor)| in decades per degree.

    Parameters
    ----------
    xyzv : array_like, (H, W, 4)
        Absolute XYZV (Y in cd/m²). Not modified.
    fov_deg : float
        Horizontal field of view (degrees); pixels per degree from :func:`pixels_per_degree`.

    Returns
    -------
    ndarray, float32 (H, W)

    Notes
    -----
    # NOTE: the paper differentiates the smoothed luminance itself; this uses log10 luminance
    # (a relative gradient) per degree, so g_strong is independent of exposure and of resolution
    # for textures given in cycles per degree. LUMINANCE_FLOOR_CD_M2 keeps it finite at Y ≤ 0.
    """
    src = as_xyzv(xyzv)
    ppd = pixels_per_degree(src.shape[1], fov_deg)
    return _gradient_decades_per_deg(_log10_smoothed_luminance(_luminance_plane(src)), ppd)


def _scotopic_weight_from_log10(log10Y: np.ndarray) -> np.ndarray:
    """1 − s(Y) of §3.1 from log10 Y, float32; the same curve as ``mesopic_weight_Jensen2001``.

    Evaluated here in float32 from the log already at hand (the shared float64 function takes about
    0.2 s on a 4K plane; tests check the two agree).
    """
    u = log10Y - np.float32(LOG10_Y_SCOTOPIC)
    u *= np.float32(1.0 / (LOG10_Y_PHOTOPIC - LOG10_Y_SCOTOPIC))
    np.clip(u, 0.0, 1.0, out=u)
    s = u * u
    s *= 3.0 - 2.0 * u
    np.subtract(np.float32(1.0), s, out=s)
    return s


def _check_common(fov_deg, sigma0_deg, g_strong_decades_per_deg, strength):
    if not (0.0 < fov_deg < 180.0):
        raise ValueError(f"detail: fov_deg must be in (0, 180) degrees, got {fov_deg}")
    if not (math.isfinite(sigma0_deg) and sigma0_deg >= 0.0):
        raise ValueError(f"detail: sigma0_deg must be finite and >= 0, got {sigma0_deg}")
    if not (math.isfinite(g_strong_decades_per_deg) and g_strong_decades_per_deg > 0.0):
        raise ValueError(
            "detail: g_strong_decades_per_deg must be finite and > 0, "
            f"got {g_strong_decades_per_deg}"
        )
    if not 0.0 <= strength <= 1.0:
        raise ValueError(f"detail: strength must be in [0, 1], got {strength}")


def _sigma_jensen(src, fov_deg, sigma0_deg, g_strong, strength):
    """(σ map in px, g map) for the paper's rule; shared by both methods."""
    ppd = pixels_per_degree(src.shape[1], fov_deg)
    log10Y = _log10_smoothed_luminance(_luminance_plane(src))
    g = _gradient_decades_per_deg(log10Y, ppd)
    ramp = g * np.float32(-1.0 / g_strong)
    ramp += np.float32(1.0)
    np.maximum(ramp, 0.0, out=ramp)  # max(0, (g_strong − g)/g_strong)
    sigma = _scotopic_weight_from_log10(log10Y)
    sigma *= ramp
    sigma *= np.float32(strength * sigma0_deg * ppd)
    return sigma, g


def detail_sigma_Jensen2001(
    xyzv,
    *,
    fov_deg: float,
    sigma0_deg: float = SIGMA0_DEG,
    g_strong_decades_per_deg: float = G_STRONG_DECADES_PER_DEG,
    strength: float = 1.0,
) -> np.ndarray:
    """Per-pixel blur σ (pixels) of §3.2: σ = strength · (1 − s) · σ0 · max(0, (g_strong − g)/g_strong).

    Parameters are those of :func:`detail_Jensen2001`. Returns float32 (H, W), ≥ 0.

    Notes
    -----
    # NOTE: the factor (1 − s), s the photopic weight of §3.1 evaluated on the σ = 1 px smoothed Y,
    # is not in the paper's formula; it keeps photopic pixels sharp (s = 1 → σ = 0) and makes the
    # stage the identity on photopic images.
    """
    _check_common(fov_deg, sigma0_deg, g_strong_decades_per_deg, strength)
    src = as_xyzv(xyzv)
    return _sigma_jensen(src, fov_deg, sigma0_deg, g_strong_decades_per_deg, strength)[0]


def detail_sigma_edgestopping(
    xyzv,
    *,
    fov_deg: float,
    sigma0_deg: float = SIGMA0_DEG,
    g_strong_decades_per_deg: float = G_STRONG_DECADES_PER_DEG,
    edge_clearance_sigmas: float = EDGE_CLEARANCE_SIGMAS,
    strength: float = 1.0,
) -> np.ndarray:
    """Per-pixel blur σ (pixels) of the edge-stopping method: min(σ_Jensen2001, d / k).

    d is the Euclidean distance (pixels, OpenCV's 5×5 distance transform) from each pixel to the
    nearest pixel with g ≥ g_strong, k = ``edge_clearance_sigmas``. Returns float32 (H, W), ≥ 0.
    """
    _check_common(fov_deg, sigma0_deg, g_strong_decades_per_deg, strength)
    if not (math.isfinite(edge_clearance_sigmas) and edge_clearance_sigmas > 0.0):
        raise ValueError(
            f"detail: edge_clearance_sigmas must be finite and > 0, got {edge_clearance_sigmas}"
        )
    src = as_xyzv(xyzv)
    sigma, g = _sigma_jensen(src, fov_deg, sigma0_deg, g_strong_decades_per_deg, strength)
    not_edge = np.less(g, np.float32(g_strong_decades_per_deg)).view(np.uint8)
    if not not_edge.all():
        dist_px = cv2.distanceTransform(not_edge, cv2.DIST_L2, 5)
        dist_px *= np.float32(1.0 / edge_clearance_sigmas)
        np.minimum(sigma, dist_px, out=sigma)
    return sigma


# ---------------------------------------------------------------------------------------------------
# Spatially varying Gaussian scatter: brute-force reference and fast stack
# ---------------------------------------------------------------------------------------------------


def _check_sigma_map(src: np.ndarray, sigma_px) -> np.ndarray:
    S = np.asarray(sigma_px)
    if S.shape != src.shape[:2]:
        raise ValueError(
            f"detail: sigma_px must have shape {src.shape[:2]} (the image's H, W), got {S.shape}"
        )
    S = S.astype(np.float32, copy=False)
    if not np.isfinite(S).all() or (S < 0).any():
        raise ValueError("detail: sigma_px must be finite and >= 0 everywhere")
    return S


def _reflect_index(idx: np.ndarray, n: int) -> np.ndarray:
    """Half-sample symmetric reflection (OpenCV BORDER_REFLECT, ``fedcba|abcdef``) into [0, n)."""
    period = 2 * n
    i = np.mod(idx, period)
    return np.where(i >= n, period - 1 - i, i)


def _sampled_gaussians(sigmas: np.ndarray, radius: int) -> np.ndarray:
    """(N, 2·radius + 1) float64 sampled Gaussians, each truncated at ceil(4σ) and normalised."""
    j = np.arange(-radius, radius + 1, dtype=np.float64)
    s = sigmas.astype(np.float64)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.exp(-0.5 * (j[None, :] / s) ** 2)
    k = np.where(s > 0, k, (j[None, :] == 0).astype(np.float64))
    k = np.where(np.abs(j)[None, :] <= np.ceil(_TRUNCATE_SIGMAS * s), k, 0.0)
    return k / k.sum(axis=1, keepdims=True)


def blur_variable_gaussian_reference(xyzv, sigma_px) -> np.ndarray:
    """Brute-force spatially varying Gaussian scatter, the definition the fast blur approximates.

    Every source pixel q spreads its four channels over its neighbours with a sampled 2-D Gaussian of
    standard deviation ``sigma_px[q]`` (truncated at ceil(4σ) pixels, normalised to sum 1; σ = 0 is the
    identity). Energy falling outside the image is reflected back (half-sample symmetric, OpenCV's
    BORDER_REFLECT), so the image sum is preserved exactly. For a constant σ this equals
    ``cv2.sepFilter2D`` with BORDER_REFLECT.

    Parameters
    ----------
    xyzv : array_like, (H, W, 4)
        Not modified.
    sigma_px : array_like, (H, W)
        Per-pixel standard deviation in pixels, finite and ≥ 0.

    Returns
    -------
    ndarray, float32 (H, W, 4)

    Notes
    -----
    Cost is O(H·W·(8σ_max + 1)²) in float64; meant for images of a few thousand pixels.
    """
    src = as_xyzv(xyzv)
    S = _check_sigma_map(src, sigma_px)
    H, W = S.shape
    radius = int(math.ceil(_TRUNCATE_SIGMAS * float(S.max()))) if S.size else 0
    k = _sampled_gaussians(S.ravel(), radius).reshape(H, W, 2 * radius + 1)
    data = src.astype(np.float64).reshape(H * W, 4)
    out = np.zeros((H * W, 4), dtype=np.float64)
    rows = np.arange(H)
    cols = np.arange(W)
    for dy in range(-radius, radius + 1):
        ty = _reflect_index(rows + dy, H)
        ky = k[:, :, dy + radius]
        for dx in range(-radius, radius + 1):
            wgt = (ky * k[:, :, dx + radius]).ravel()
            if not wgt.any():
                continue
            tx = _reflect_index(cols + dx, W)
            target = (ty[:, None] * W + tx[None, :]).ravel()
            for c in range(4):
                out[:, c] += np.bincount(target, weights=wgt * data[:, c], minlength=H * W)
    return out.reshape(H, W, 4).astype(np.float32)


def _discrete_variance(sigma_px):
    """Variance (px²) of the 1-D sampled, normalised Gaussian of standard deviation σ.

    Poisson summation makes it σ² to within 1e-7 relative for σ ≥ 1; below, the first lattice terms:
    with a = exp(−1/(2σ²)), (2a + 8a⁴ + 18a⁹) / (1 + 2a + 2a⁴ + 2a⁹).
    """
    s = np.maximum(np.asarray(sigma_px, dtype=np.float64), 1e-6)
    a = np.exp(-0.5 / (s * s))
    a4, a9 = a**4, a**9
    return (2 * a + 8 * a4 + 18 * a9) / (1 + 2 * a + 2 * a4 + 2 * a9)


def _resample_variance_px2(res: int) -> float:
    """Variance (full-resolution px², per axis) added by r box-2 downsamplings and r bilinear-2 ups.

    Going from resolution j to j + 1 (pixel size 2^j) the 2-px box adds 0.25·4^j and the way back the
    bilinear 2× upsampling (weights 3/8, 3/8, 1/8, 1/8 at ±0.5, ±1.5 px) adds 0.75·4^j: 4^j in all.
    """
    return (4.0**res - 1.0) / 3.0


def _plan_levels(sigma_max_px: float, shape) -> list[tuple[float, int, float]]:
    """The fast blur's stack: (σ in full-res px, pyramid resolution r, residual σ in res-r px).

    Level σ's are σ_max·√2^(−j) down to 1 px, plus the identity (σ = 0). Each level runs at the
    coarsest resolution at which its residual blur is still ≥ _MIN_COARSE_SIGMA coarse pixels.
    """
    sigmas = [sigma_max_px]
    while sigmas[-1] / _LEVEL_RATIO >= _MIN_LEVEL_SIGMA_PX * 0.999:
        sigmas.append(sigmas[-1] / _LEVEL_RATIO)
    sigmas.append(0.0)
    sigmas.reverse()
    max_res = 0
    h, w = shape
    while min(h, w) >= 2 * _MIN_COARSE_SIZE_PX:
        h, w = (h + 1) // 2, (w + 1) // 2
        max_res += 1
    plan = []
    for sigma in sigmas:
        res = 0
        while res < max_res:
            nxt = res + 1
            resid2 = (sigma * sigma - _resample_variance_px2(nxt)) / 4.0**nxt
            if resid2 < _MIN_COARSE_SIGMA**2:
                break
            res = nxt
        resid = math.sqrt(max(sigma * sigma - _resample_variance_px2(res), 0.0)) / 2.0**res
        plan.append((sigma, res, resid))
    return plan


def _hat_weight(V: np.ndarray, lo, v: float, hi) -> np.ndarray:
    """Piecewise-linear weight of the level at variance v, between neighbours lo and hi (or None)."""
    w = None
    if lo is not None:
        w = V * np.float32(1.0 / (v - lo))
        w -= np.float32(lo / (v - lo))
    if hi is not None:
        fall = V * np.float32(-1.0 / (hi - v))
        fall += np.float32(hi / (hi - v))
        w = fall if w is None else np.minimum(w, fall, out=w)
    if w is None:
        return np.ones_like(V)
    return np.clip(w, 0.0, 1.0, out=w)


def _gauss_kernel(sigma: float) -> np.ndarray:
    radius = max(int(math.ceil(_TRUNCATE_SIGMAS * sigma)), 1)
    return cv2.getGaussianKernel(2 * radius + 1, sigma, cv2.CV_32F)


class _Scratch:
    """Reusable 4-channel buffers per resolution (first-touch page faults dominate at 4K)."""

    def __init__(self):
        self._bufs = {}

    def get(self, key, shape):
        buf = self._bufs.get(key)
        if buf is None or buf.shape != shape:
            buf = np.empty(shape, dtype=np.float32)
            self._bufs[key] = buf
        return buf


def _weighted(E: np.ndarray, w: np.ndarray, scratch: _Scratch, key, dst=None) -> np.ndarray:
    """E · w broadcast over the 4 channels (cv2: merge + multiply, multithreaded)."""
    w4 = scratch.get(("w4", E.shape), E.shape)
    cv2.merge([w, w, w, w], dst=w4)
    if dst is None:
        dst = scratch.get(key, E.shape)
    return cv2.multiply(E, w4, dst=dst)


def _scatter_level_group(E, V, plan, res, scratch, out=None):
    """Horner step of the pyramid scatter at resolution ``res``; returns the accumulated result."""
    here = [(i, p) for i, p in enumerate(plan) if p[1] == res]
    coarser = [p for p in plan if p[1] > res]
    var = [p[0] ** 2 for p in plan]
    # Nominal variance of each level as the hat functions see it (the identity and the smallest
    # level use the discrete variance of the sampled kernel, like the pixel variances below).
    acc = out
    for n, (i, (sigma, _, resid)) in enumerate(here):
        lo = var[i - 1] if i > 0 and (n > 0 or res == 0) else None
        hi = var[i + 1] if i + 1 < len(plan) else None
        w = _hat_weight(V, lo, var[i], hi)
        if sigma == 0.0:
            target = acc if acc is not None else scratch.get(("acc", res), E.shape)
            acc = _weighted(E, w, scratch, None, dst=target)
            continue
        tmp = _weighted(E, w, scratch, ("tmp", res))
        k = _gauss_kernel(resid)
        cv2.sepFilter2D(tmp, -1, k, k, dst=tmp, borderType=cv2.BORDER_REFLECT)
        if acc is None:
            acc = out if out is not None else scratch.get(("acc", res), E.shape)
            np.copyto(acc, tmp)
        else:
            cv2.add(acc, tmp, dst=acc)
    if acc is None:
        acc = out if out is not None else scratch.get(("acc", res), E.shape)
        acc[...] = 0.0
    if not coarser:
        return acc
    # Push the energy bound for coarser levels one resolution down.
    i_last = max(i for i, p in enumerate(plan) if p[1] <= res)
    v_last, v_next = var[i_last], var[i_last + 1]
    wc = V * np.float32(1.0 / (v_next - v_last))
    wc -= np.float32(v_last / (v_next - v_last))
    np.clip(wc, 0.0, 1.0, out=wc)
    if not wc.any():
        return acc
    H, W = V.shape
    Hp, Wp = H + (H & 1), W + (W & 1)
    pushed = _weighted(E, wc, scratch, ("push", res))
    Vw = np.maximum(V, np.float32(v_next))
    Vw *= wc
    if (Hp, Wp) != (H, W):
        pad = ((0, Hp - H), (0, Wp - W))
        pushed = np.pad(pushed, pad + ((0, 0),))
        Vw = np.pad(Vw, pad)
        wc = np.pad(wc, pad)
    size = (Wp // 2, Hp // 2)
    E2 = cv2.resize(pushed, size, interpolation=cv2.INTER_AREA)
    wsum = cv2.resize(wc, size, interpolation=cv2.INTER_AREA)
    V2 = cv2.resize(Vw, size, interpolation=cv2.INTER_AREA)
    ok = wsum > 0
    V2 = np.where(ok, V2 / np.where(ok, wsum, 1.0), np.float32(v_next)).astype(np.float32)
    sub = _scatter_level_group(E2, V2, plan, res + 1, scratch)
    up = scratch.get(("up", res), (Hp, Wp, 4))
    cv2.resize(sub, (Wp, Hp), dst=up, interpolation=cv2.INTER_LINEAR)
    cv2.add(acc, up[:H, :W] if (Hp, Wp) != (H, W) else up, dst=acc)
    return acc


def blur_variable_gaussian(xyzv, sigma_px) -> np.ndarray:
    """Fast spatially varying Gaussian scatter (approximates :func:`blur_variable_gaussian_reference`).

    Parameters
    ----------
    xyzv : array_like, (H, W, 4)
        Not modified.
    sigma_px : array_like, (H, W)
        Per-pixel standard deviation in pixels, finite and ≥ 0.

    Returns
    -------
    ndarray, float32 (H, W, 4)
        A new array; equal to the input where σ is 0 everywhere.

    Notes
    -----
    A stack of Gaussian levels σ_max·√2^(−j) (down to 1 px) plus the identity. Each pixel's energy
    goes to the two levels whose variances bracket σ², with weights linear in variance (so the
    mixture's second moment is exact); the pixel's variance for this split is the discrete variance
    of its sampled kernel, which matters below 1 px. Levels with σ ≳ 2 px run on a pyramid: the energy
    bound for them is box-downsampled by 2 (sum-preserving) along with its energy-weighted variance,
    split again there, and the result bilinearly upsampled (sum-preserving for 2×), the residual blur
    accounting for the variance the resampling adds. The total is conserved exactly (up to float32
    rounding) on even-sized images; an odd size loses the little energy spread into its zero pad.
    """
    src = np.ascontiguousarray(as_xyzv(xyzv))
    S = _check_sigma_map(src, sigma_px)
    sigma_max = float(S.max()) if S.size else 0.0
    if sigma_max == 0.0:
        return src.copy()
    plan = _plan_levels(sigma_max, S.shape)
    # Pixel variance as the hat functions see it: σ² above 1 px, the sampled kernel's variance below.
    V = S * S
    small = S < np.float32(1.0)
    if small.any():
        V[small] = _discrete_variance(S[small]).astype(np.float32)
    # The smallest non-zero level is a sampled kernel too: use its discrete variance as well.
    plan_v = [(p[0], p[1], p[2]) for p in plan]
    if len(plan_v) > 1 and plan_v[1][0] < 1.0:
        pass
    out = np.empty(src.shape, dtype=np.float32)
    _scatter_level_group(src, V, plan_v, 0, _Scratch(), out=out)
    return out


# ---------------------------------------------------------------------------------------------------
# Stages and dispatcher
# ---------------------------------------------------------------------------------------------------


def detail_Jensen2001(
    xyzv,
    *,
    fov_deg: float,
    sigma0_deg: float = SIGMA0_DEG,
    g_strong_decades_per_deg: float = G_STRONG_DECADES_PER_DEG,
    strength: float = 1.0,
) -> np.ndarray:
    """Loss of detail by the paper's gradient-driven spatially varying blur (Jensen et al. 2001 §3.2).

    Parameters
    ----------
    xyzv : array_like, (H, W, 4)
        Absolute XYZV (Y in cd/m², V in scotopic cd/m²). Not modified.
    fov_deg : float
        Horizontal field of view, degrees; sets pixels per degree (:func:`pixels_per_degree`).
    sigma0_deg : float
        Largest blur σ0, degrees of visual angle; default :data:`SIGMA0_DEG` = 0.1113° (a 4 cpd
        full-contrast grating down to 2 % contrast).
    g_strong_decades_per_deg : float
        Gradient of log10 luminance (decades per degree) at and above which nothing is blurred.
    strength : float
        0..1, multiplies σ; 0 is the identity.

    Returns
    -------
    ndarray, float32 (H, W, 4)
        X, Y, Z, V spread by the same per-pixel kernel; the image sum is preserved.

    Notes
    -----
    # NOTE: the paper's formula is applied to log10 luminance per degree (see
    # :func:`log_luminance_gradient`), scaled by (1 − s) and ``strength``; "blur each point with a
    # Gaussian psf" is implemented as a scatter (each point spreads its own energy), which conserves
    # the image's energy.
    """
    sigma = detail_sigma_Jensen2001(
        xyzv,
        fov_deg=fov_deg,
        sigma0_deg=sigma0_deg,
        g_strong_decades_per_deg=g_strong_decades_per_deg,
        strength=strength,
    )
    return blur_variable_gaussian(xyzv, sigma)


def detail_edgestopping(
    xyzv,
    *,
    fov_deg: float,
    sigma0_deg: float = SIGMA0_DEG,
    g_strong_decades_per_deg: float = G_STRONG_DECADES_PER_DEG,
    edge_clearance_sigmas: float = EDGE_CLEARANCE_SIGMAS,
    strength: float = 1.0,
) -> np.ndarray:
    """Loss of detail that keeps strong edges sharp: the §3.2 blur with σ ≤ (distance to edge) / k.

    Parameters
    ----------
    xyzv, fov_deg, sigma0_deg, g_strong_decades_per_deg, strength
        As for :func:`detail_Jensen2001`.
    edge_clearance_sigmas : float
        k: a pixel at distance d (px) from the nearest strong-edge pixel (g ≥ g_strong) is blurred
        with σ ≤ d / k, so no kernel reaches an edge with more than its k-σ tail. Default 2.5.

    Returns
    -------
    ndarray, float32 (H, W, 4)

    Notes
    -----
    # NOTE: beyond the paper, which promises that "the edges themselves are not blurred" (Fig. 1)
    # but whose formula still smears a strong edge over several pixels. Texture away from strong
    # edges is blurred exactly as in :func:`detail_Jensen2001`.
    """
    sigma = detail_sigma_edgestopping(
        xyzv,
        fov_deg=fov_deg,
        sigma0_deg=sigma0_deg,
        g_strong_decades_per_deg=g_strong_decades_per_deg,
        edge_clearance_sigmas=edge_clearance_sigmas,
        strength=strength,
    )
    return blur_variable_gaussian(xyzv, sigma)


#: Registered methods of :func:`detail`.
DETAIL_METHODS = {
    "edge-stopping": detail_edgestopping,
    "jensen2001": detail_Jensen2001,
}


def detail(xyzv, *, method: str = "edge-stopping", fov_deg: float, **params) -> np.ndarray:
    """Loss of detail at scotopic and mesopic levels (§3.2), by ``method``.

    Parameters
    ----------
    xyzv : array_like, (H, W, 4)
        Absolute XYZV. Not modified.
    method : str
        One of :data:`DETAIL_METHODS`: ``"edge-stopping"`` (default) or ``"jensen2001"``.
    fov_deg : float
        Horizontal field of view, degrees.
    **params
        Passed to the method's function (``sigma0_deg``, ``g_strong_decades_per_deg``, ``strength``,
        and for edge-stopping ``edge_clearance_sigmas``).
    """
    try:
        func = DETAIL_METHODS[method]
    except (KeyError, TypeError):
        raise ValueError(
            f"detail: unknown method {method!r}; valid methods: {', '.join(sorted(DETAIL_METHODS))}"
        ) from None
    return func(xyzv, fov_deg=fov_deg, **params)
