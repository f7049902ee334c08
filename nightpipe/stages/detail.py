"""Loss of detail — Jensen et al. 2001, §3.2 — and an edge-stopping variant that goes beyond it.

Reference: H. W. Jensen, F. Durand, M. M. Stark, S. Premoze, J. Dorsey, P. Shirley, "A
Physically-Based Night Sky Model", SIGGRAPH 2001, §3.2 (after Cornsweet & Yellott 1985 and
Ferwerda, Pattanaik, Shirley & Greenberg 1996).

Under moonlight the rods cannot resolve fine texture, yet (paper, Fig. 1) "loss of detail occurs
only inside edges; the edges themselves are not blurred". The paper blurs each point of the image
with a Gaussian point-spread function whose standard deviation falls with the local edge strength:

    g = |∇ (G_1px ∗ Y)|                     gradient magnitude of the σ = 1 px smoothed luminance
    σ = σ0 · (g_strong − g) / g_strong      (no blur where g ≥ g_strong)

σ0 is calibrated so that the finest grating visible under moonlight, about 4 cycles per degree, is
just invisible; g_strong is set empirically. What this module fixes (each on its constant below):

- g is the gradient of log10 luminance, in decades per degree of visual angle (a relative gradient,
  |∇Y| / (Y ln 10)), so that g_strong depends neither on the exposure of an absolute-unit image nor,
  for textures given in cycles per degree, on its resolution.
- σ0 is the Gaussian that takes a full-contrast 4 cpd grating down to a 2 % contrast threshold,
  exp(−2π² σ0² f²) = 0.02, σ0 = 0.1113°; in pixels it follows from the field of view.
- σ is multiplied by (1 − s), s the photopic weight of §3.1, so photopic pixels stay sharp, and by
  ``strength`` in [0, 1] (0 is the identity).

Two methods (:data:`DETAIL_METHODS`):

``"jensen2001"``
    The paper's gradient-driven blur. Its limit: pixels a little way off a strong edge have a small
    gradient, get most of σ0 and spread light across the edge, which is smeared over a few pixels
    (``bench/detail_validation.py`` prints the 10-90 % width of a 10:1 step before and after).
``"edge-stopping"`` (default)
    The same σ, and in addition σ ≤ d / k, d the distance (px) to the nearest strong-edge pixel
    (g ≥ g_strong), k = ``edge_clearance_sigmas``: no kernel reaches a strong edge with more than
    its k-σ tail, so edges stay sharp while texture away from them gets the full σ0.

Both scatter: each source pixel spreads its own energy with its own normalised kernel, so the image
sum is preserved, and X, Y, Z and V are spread by the same kernel (colour and V stay consistent).

The fast blur (:func:`blur_variable_gaussian`) is a stack of Gaussian levels σ_j: each pixel's
energy is split between the two levels whose variances bracket its own, linearly in variance (the
mixture has the exact second moment), summed in Horner form (the running sum is blurred by the
step from each level to the next one down), with the coarse levels on a pyramid (cv2.pyrDown /
pyrUp, both sum-preserving) to which the energy and its variance are pushed down, in cache-sized
row strips.
:func:`blur_variable_gaussian_reference` is the brute-force per-pixel definition, for small images.

Known limit: g comes from the 1 px smoothed luminance, as in the paper, so pixel-scale noise of a
few tens of percent (a low-sample render) at high pixels per degree exceeds g_strong and is kept
sharp like an edge; an edge detector at the acuity scale would not have this problem.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass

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
    "LEVEL_RATIO",
    "DETAIL_METHODS",
    "sigma0_deg_for_grating",
    "gaussian_mtf",
    "log_luminance_gradient",
    "detail_sigma_Jensen2001",
    "detail_sigma_edgestopping",
    "blur_variable_gaussian",
    "blur_variable_gaussian_reference",
    "detail_Jensen2001",
    "detail_edgestopping",
    "detail",
    "grating_step_image",
    "grating_contrast",
    "edge_width_10_90_px",
]

#: Finest grating visible under moonlight, cycles per degree (paper §3.2, after Ferwerda et al.
#: 1996).
ACUITY_GRATING_CPD = 4.0
#: Michelson contrast below which a grating is taken as invisible to the viewer of the display.
#: 2 % is a conservative photopic threshold near 4 cpd: peak contrast sensitivity is about 100-300
#: at 3-5 cpd for photopic luminances (Campbell & Robson 1968; van Nes & Bouman 1967), thresholds of
#: 0.3-1 % in the fovea, higher off-axis and for brief viewing.
GRATING_CONTRAST_THRESHOLD = 0.02
#: Largest blur σ0, degrees of visual angle: the Gaussian whose modulation transfer
#: exp(−2π² σ0² f²) takes a full-contrast (Michelson 1) grating at f = 4 cpd down to the 2 %
#: threshold, σ0 = sqrt(ln(1/0.02) / (2π² · 16)) = 0.11130° (paper §3.2: "barely invisible").
SIGMA0_DEG = math.sqrt(math.log(1.0 / GRATING_CONTRAST_THRESHOLD)) / (
    math.pi * math.sqrt(2.0) * ACUITY_GRATING_CPD
)
#: Standard deviation (pixels) of the Gaussian applied before differentiation (paper §3.2: "a value
#: of 1.0 inter-pixel distance was used").
GRADIENT_SMOOTHING_PX = 1.0
#: g_strong: the smallest gradient of log10 luminance (decades per degree of visual angle), after
#: the 1 px smoothing, that gets no blur. Set, as in the paper, empirically, between two patterns
#: (measured at 25.3 px/degree, 20° over 512 px): a 4 cpd sinusoid of Michelson contrast 0.2 peaks
#: at 1.13 (texture to remove; 2π·4·m / ln 10 = 2.18 before smoothing) and a 10:1 step at 8.6
#: (an edge to keep). 4 decades/degree is reached by a step of 2.85:1, or by a 4 cpd sinusoid of
#: Michelson contrast 0.66.
G_STRONG_DECADES_PER_DEG = 4.0
#: Luminance (cd/m²) below which Y is clamped before taking log10: about the absolute threshold of
#: dark-adapted vision (the usual figure, e.g. Hood & Finkelstein 1986), so that relative
#: differences among invisible, zero or negative pixels do not count as edges.
LUMINANCE_FLOOR_CD_M2 = 1e-6
#: Edge-stopping clearance k: σ ≤ d / 2.5 with d the distance (px) to the nearest strong-edge pixel,
#: so the part of a kernel that reaches the edge is its tail beyond 2.5 σ (0.6 % of its energy in
#: 1-D).
EDGE_CLEARANCE_SIGMAS = 2.5
#: Default ratio of standard deviations between adjacent levels of the fast blur (variance ratio 2).
LEVEL_RATIO = math.sqrt(2.0)

#: Gaussian kernels are truncated at this many standard deviations (both implementations).
_TRUNCATE_SIGMAS = 3.5
#: Smallest non-zero level (px). Below it the per-pixel kernel is the identity blended with the
#: √2 px Gaussian, weight σ²/2 (variance σ²): the shape of a blur of about a pixel is anyway a
#: matter of how it is sampled, and this saves one full-resolution level of the fast blur.
_MIN_LEVEL_SIGMA_PX = math.sqrt(2.0)
#: A level opens a coarser pyramid resolution only if, after the down/up resampling, at least this
#: much variance (coarse px²) of blur is left to apply there (keeps aliasing and imaging small).
_MIN_EXTRA_VAR = 0.25
#: The pyramid stops before an axis gets shorter than this (pixels).
_MIN_COARSE_SIZE_PX = 8
#: Images of at least this many pixels take the distance to edges on 2×2 blocks (see
#: _distance_to_edges).
_HALF_RES_DISTANCE_PX = 2**20
#: Bytes of one 4-channel float32 strip buffer in the fast blur (rows = this / (16 · width)).
_STRIP_BYTES = 16 * 2**20
_LN10 = math.log(10.0)


# --------------------------------------------------------------------------------------------------
# Calibration helpers
# --------------------------------------------------------------------------------------------------


def sigma0_deg_for_grating(
    frequency_cpd: float = ACUITY_GRATING_CPD,
    contrast_threshold: float = GRATING_CONTRAST_THRESHOLD,
) -> float:
    """Standard deviation (degrees) of the Gaussian that makes a full-contrast grating invisible.

    Solves exp(−2π² σ² f²) = contrast_threshold, the calibration of paper §3.2 ("made the grating
    barely invisible").

    Examples
    --------
    >>> round(sigma0_deg_for_grating(4.0, 0.02), 5)
    0.1113
    """
    if not frequency_cpd > 0:
        raise ValueError(f"detail: frequency_cpd must be positive, got {frequency_cpd}")
    if not 0.0 < contrast_threshold < 1.0:
        raise ValueError(f"detail: contrast_threshold must be in (0, 1), got {contrast_threshold}")
    return math.sqrt(math.log(1.0 / contrast_threshold)) / (
        math.pi * math.sqrt(2.0) * frequency_cpd
    )


def gaussian_mtf(sigma_deg: float, frequency_cpd: float = ACUITY_GRATING_CPD) -> float:
    """Fraction of a sinusoid's contrast kept by a Gaussian blur: exp(−2π² σ² f²).

    Examples
    --------
    >>> round(gaussian_mtf(SIGMA0_DEG), 6)
    0.02
    """
    return math.exp(-2.0 * math.pi**2 * sigma_deg**2 * frequency_cpd**2)


# --------------------------------------------------------------------------------------------------
# Per-pixel standard deviation maps
# --------------------------------------------------------------------------------------------------


def _number(name: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"detail: {name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"detail: {name} must be finite, got {value!r}")
    return x


def _check_fov(fov_deg) -> float:
    fov = _number("fov_deg", fov_deg)
    if not 0.0 < fov < 180.0:
        raise ValueError(f"detail: fov_deg must be in (0, 180) degrees, got {fov_deg!r}")
    return fov


def _check_params(fov_deg, sigma0_deg, g_strong_decades_per_deg, strength, clearance=None):
    """(fov, σ0, g_strong, strength, clearance) as floats; a ValueError names a bad one."""
    fov = _check_fov(fov_deg)
    sigma0 = _number("sigma0_deg", sigma0_deg)
    if sigma0 < 0.0:
        raise ValueError(f"detail: sigma0_deg must be >= 0, got {sigma0_deg!r}")
    g_strong = _number("g_strong_decades_per_deg", g_strong_decades_per_deg)
    if g_strong <= 0.0:
        raise ValueError(
            f"detail: g_strong_decades_per_deg must be > 0, got {g_strong_decades_per_deg!r}"
        )
    s = _number("strength", strength)
    if not 0.0 <= s <= 1.0:
        raise ValueError(f"detail: strength must be in [0, 1], got {strength!r}")
    if clearance is not None:
        clearance = _number("edge_clearance_sigmas", clearance)
        if clearance <= 0.0:
            raise ValueError(f"detail: edge_clearance_sigmas must be > 0, got {clearance!r}")
    return fov, sigma0, g_strong, s, clearance


class _Workspace:
    """Scratch memory reused within one call.

    At 4K the first touch of fresh pages (the kernel zeroing them) costs about as much as the
    arithmetic, so the many passes share a few buffers, handed out by name as views of flat arrays
    that only grow. Created per call: no state survives it.
    """

    def __init__(self):
        self._mem = {}

    def get(self, name, shape, dtype=np.float32) -> np.ndarray:
        n = math.prod(shape)
        key = (name, np.dtype(dtype).str)
        mem = self._mem.get(key)
        if mem is None or mem.size < n:
            mem = np.empty(n, dtype=dtype)
            self._mem[key] = mem
        return mem[:n].reshape(shape)


def _ln_smoothed_luminance(src: np.ndarray, ws: _Workspace) -> np.ndarray:
    """ln(max(G_1px ∗ Y, floor)) of the rows of ``src``, float32 (H, W), NaN treated as black."""
    n, W = src.shape[:2]
    Y = cv2.extractChannel(src, 1, dst=ws.get("Y", (n, W)))
    radius = int(math.ceil(_TRUNCATE_SIGMAS * GRADIENT_SMOOTHING_PX))
    size = 2 * radius + 1
    lnY = ws.get("lnY", (n, W))
    cv2.GaussianBlur(Y, (size, size), GRADIENT_SMOOTHING_PX, dst=lnY, borderType=cv2.BORDER_REFLECT)
    cv2.patchNaNs(lnY, 0.0)
    cv2.max(lnY, LUMINANCE_FLOOR_CD_M2, dst=lnY)
    cv2.min(lnY, 1e30, dst=lnY)  # +inf would make the gradient NaN
    return cv2.log(lnY, dst=lnY)


def _gradient(lnY: np.ndarray, ws: _Workspace) -> np.ndarray:
    """|∇ ln Y| in ln-units per pixel, central differences (BORDER_REFLECT), float32 (H, W).

    Times ``_gradient_scale(ppd)`` it is |∇ log10 Y| in decades per degree.
    """
    H, W = lnY.shape
    gx = ws.get("gx", lnY.shape)
    gy = ws.get("gy", lnY.shape)
    if W > 1:
        cv2.subtract(lnY[:, 2:], lnY[:, :-2], dst=gx[:, 1:-1])
        cv2.subtract(lnY[:, 1:2], lnY[:, 0:1], dst=gx[:, 0:1])  # reflect: lnY[−1] = lnY[0]
        cv2.subtract(lnY[:, -1:], lnY[:, -2:-1], dst=gx[:, -1:])
    else:
        gx.fill(0.0)
    if H > 1:
        cv2.subtract(lnY[2:], lnY[:-2], dst=gy[1:-1])
        cv2.subtract(lnY[1:2], lnY[0:1], dst=gy[0:1])
        cv2.subtract(lnY[-1:], lnY[-2:-1], dst=gy[-1:])
    else:
        gy.fill(0.0)
    return cv2.magnitude(gx, gy, magnitude=gx)


def _gradient_scale(px_per_deg: float) -> float:
    """Decades per degree per unit of :func:`_gradient`: ([−1, 0, 1] / 2) · ppd / ln 10."""
    return 0.5 * px_per_deg / _LN10


#: Rows a strip of the σ map needs beyond its own: the 1 px smoothing (4) and the difference (1).
_SIGMA_HALO = 6


def log_luminance_gradient(xyzv, *, fov_deg: float) -> np.ndarray:
    """The edge strength g of §3.2: |∇ log10 max(G_1px ∗ Y, floor)| in decades per degree.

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
    # NOTE: the paper differentiates the smoothed luminance itself; this differentiates its log10,
    # per degree, so that g_strong is independent of exposure and, for textures in cycles per
    # degree, of resolution. LUMINANCE_FLOOR_CD_M2 keeps it finite where Y ≤ 0.
    """
    fov_deg = _check_fov(fov_deg)
    src = np.ascontiguousarray(as_xyzv(xyzv))
    g = _gradient(_ln_smoothed_luminance(src, _Workspace()), _Workspace())
    return cv2.multiply(g, _gradient_scale(pixels_per_degree(src.shape[1], fov_deg)))


def _scotopic_factor(lnY: np.ndarray, ws: _Workspace) -> np.ndarray:
    """1 − s(Y) of §3.1 from ln Y, float32: the same curve as ``mesopic_weight_Jensen2001``.

    Evaluated here in float32 with OpenCV from the log already at hand (the shared float64 function
    takes about 0.2 s on a 4K plane; the tests check that the two agree):
    u = clip((log10 Y + 2) / 2.6, 0, 1), 1 − s = 1 − u²(3 − 2u) = 1 + u²(2u − 3).
    """
    span = LOG10_Y_PHOTOPIC - LOG10_Y_SCOTOPIC
    u = ws.get("u", lnY.shape)
    out = ws.get("factor", lnY.shape)
    cv2.addWeighted(lnY, 1.0 / (span * _LN10), lnY, 0.0, -LOG10_Y_SCOTOPIC / span, dst=u)
    cv2.threshold(u, 1.0, 0.0, cv2.THRESH_TRUNC, dst=u)
    cv2.threshold(u, 0.0, 0.0, cv2.THRESH_TOZERO, dst=u)
    cv2.addWeighted(u, 2.0, u, 0.0, -3.0, dst=out)  # 2u − 3
    cv2.multiply(out, u, dst=out)
    cv2.multiply(out, u, dst=out)
    return cv2.add(out, 1.0, dst=out)


def _distance_to_edges(not_edge: np.ndarray, ws: _Workspace) -> np.ndarray:
    """A lower bound (px) on each pixel's Euclidean distance to the nearest edge pixel (0 in
    ``not_edge``), float32 (H, W).

    OpenCV's distance transform is single-threaded (about 40 ms on a 4K frame), so on large images
    it runs on 2×2 blocks (a block is an edge block if it holds an edge pixel): with d the block
    distance, a pixel's true distance is at least 2d − √2 (both pixels may sit anywhere in their
    blocks); 0.96 covers the 3×3 chamfer's overestimate. Small images use the full-resolution
    transform.
    """
    H, W = not_edge.shape
    if H * W < _HALF_RES_DISTANCE_PX:
        return cv2.distanceTransform(not_edge, cv2.DIST_L2, 3, dst=ws.get(("E2", 0), (H, W)))
    h2, w2 = (H + 1) // 2, (W + 1) // 2
    padded = not_edge
    if (H, W) != (2 * h2, 2 * w2):
        padded = cv2.copyMakeBorder(not_edge, 0, 2 * h2 - H, 0, 2 * w2 - W, cv2.BORDER_REPLICATE)
    blocks = cv2.resize(padded, (w2, h2), interpolation=cv2.INTER_AREA)  # 255 only if no edge
    cv2.threshold(blocks, 254, 255, cv2.THRESH_BINARY, dst=blocks)
    d = cv2.distanceTransform(blocks, cv2.DIST_L2, 3)
    cv2.addWeighted(d, 2.0 * 0.96, d, 0.0, -math.sqrt(2.0), dst=d)
    cv2.threshold(d, 0.0, 0.0, cv2.THRESH_TOZERO, dst=d)
    full = ws.get(("E2", 0), (2 * h2, 2 * w2))
    cv2.resize(d, (2 * w2, 2 * h2), dst=full, interpolation=cv2.INTER_NEAREST)
    return full[:H, :W]


def _sigma_map(src, fov_deg, sigma0_deg, g_strong, strength, clearance, ws=None):
    """Per-pixel σ (px), float32 (H, W), in row strips; ``clearance`` None for the paper's rule."""
    ws = ws if ws is not None else _Workspace()
    H, W = src.shape[:2]
    sigma = np.zeros((H, W), dtype=np.float32)
    if H * W == 0:
        return sigma
    ppd = pixels_per_degree(W, fov_deg)
    sigma0_px = float(sigma0_deg * ppd * strength)
    if sigma0_px == 0.0:
        return sigma
    g_strong_raw = g_strong / _gradient_scale(ppd)
    not_edge = ws.get("not_edge", (H, W), np.uint8) if clearance is not None else None
    ln_min = math.inf
    for y0, y1, ys, ye in _strips(H, W, _SIGMA_HALO):
        r0, r1 = y0 - ys, y1 - ys
        lnY = _ln_smoothed_luminance(src[ys:ye], ws)
        g = _gradient(lnY, ws)[r0:r1]
        lnY = lnY[r0:r1]
        lo, hi, _, _ = cv2.minMaxLoc(lnY)
        ln_min = min(ln_min, lo)
        rows = sigma[y0:y1]
        # σ0 · max(0, (g_strong − g) / g_strong)
        cv2.addWeighted(g, -sigma0_px / g_strong_raw, g, 0.0, sigma0_px, dst=rows)
        cv2.threshold(rows, 0.0, 0.0, cv2.THRESH_TOZERO, dst=rows)
        if hi > LOG10_Y_SCOTOPIC * _LN10:  # some pixels here are not fully scotopic
            cv2.multiply(rows, _scotopic_factor(lnY, ws), dst=rows)
        if not_edge is not None:  # 255 off the strong edges, 0 on them
            cv2.compare(g, g_strong_raw, cv2.CMP_LT, dst=not_edge[y0:y1])
    if ln_min >= LOG10_Y_PHOTOPIC * _LN10:  # all photopic: s = 1, σ = 0
        sigma.fill(0.0)
        return sigma
    if not_edge is not None and cv2.countNonZero(not_edge) < not_edge.size:
        dist_px = _distance_to_edges(not_edge, ws)
        cv2.multiply(dist_px, 1.0 / clearance, dst=dist_px)
        cv2.min(sigma, dist_px, dst=sigma)
    cv2.patchNaNs(sigma, 0.0)
    return sigma


def detail_sigma_Jensen2001(
    xyzv,
    *,
    fov_deg: float,
    sigma0_deg: float = SIGMA0_DEG,
    g_strong_decades_per_deg: float = G_STRONG_DECADES_PER_DEG,
    strength: float = 1.0,
) -> np.ndarray:
    """Per-pixel blur σ (pixels) of §3.2: strength · (1 − s) · σ0 · max(0, 1 − g / g_strong).

    Parameters are those of :func:`detail_Jensen2001`. Returns float32 (H, W), ≥ 0.

    Notes
    -----
    # NOTE: the factor (1 − s), s the photopic weight of §3.1 on the σ = 1 px smoothed Y, is not in
    # the paper's formula; it keeps photopic pixels sharp and makes the stage the identity on
    # photopic images.
    """
    params = _check_params(fov_deg, sigma0_deg, g_strong_decades_per_deg, strength)
    return _sigma_map(np.ascontiguousarray(as_xyzv(xyzv)), *params)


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

    d is the distance (pixels) from each pixel to the nearest pixel with g ≥ g_strong (OpenCV's
    3×3-mask distance transform, within about 5 % of the Euclidean distance) and
    k = ``edge_clearance_sigmas``. Parameters are those of :func:`detail_edgestopping`. Returns
    float32 (H, W), ≥ 0.
    """
    params = _check_params(
        fov_deg, sigma0_deg, g_strong_decades_per_deg, strength, edge_clearance_sigmas
    )
    return _sigma_map(np.ascontiguousarray(as_xyzv(xyzv)), *params)


# --------------------------------------------------------------------------------------------------
# Spatially varying Gaussian scatter: brute-force reference
# --------------------------------------------------------------------------------------------------


def _check_sigma_map(src: np.ndarray, sigma_px) -> np.ndarray:
    S = np.asarray(sigma_px)
    if S.shape != src.shape[:2]:
        raise ValueError(
            f"detail: sigma_px must have shape {src.shape[:2]} (the image's H, W), got {S.shape}"
        )
    S = np.ascontiguousarray(S, dtype=np.float32)
    if S.size and not (np.isfinite(S).all() and cv2.minMaxLoc(S)[0] >= 0.0):
        raise ValueError("detail: sigma_px must be finite and >= 0 everywhere")
    return S


def _reflect_index(idx: np.ndarray, n: int) -> np.ndarray:
    """Half-sample symmetric reflection (OpenCV BORDER_REFLECT, ``fedcba|abcdef``) into [0, n)."""
    period = 2 * n
    i = np.mod(idx, period)
    return np.where(i >= n, period - 1 - i, i)


def _kernel_family(sigmas: np.ndarray, radius: int) -> tuple[np.ndarray, np.ndarray]:
    """The per-pixel blur family, as 1-D Gaussians (N, 2·radius + 1) and identity blends (N,).

    The 2-D kernel of a pixel with standard deviation σ is ``w · g ⊗ g + (1 − w) · δ`` where g is
    the sampled Gaussian of max(σ, σ1) truncated at ceil(3.5σ) and normalised, w = min(σ / σ1, 1)²
    and σ1 = √2 px (below σ1: the identity blended with the σ1 Gaussian, with variance σ²).
    """
    j = np.arange(-radius, radius + 1, dtype=np.float64)
    sig = sigmas.astype(np.float64)
    s = np.maximum(sig, _MIN_LEVEL_SIGMA_PX)[:, None]
    g = np.exp(-0.5 * (j[None, :] / s) ** 2)
    g = np.where(np.abs(j)[None, :] <= np.ceil(_TRUNCATE_SIGMAS * s), g, 0.0)
    g /= g.sum(axis=1, keepdims=True)
    blend = np.minimum(sig / _MIN_LEVEL_SIGMA_PX, 1.0) ** 2
    return g, blend


def blur_variable_gaussian_reference(xyzv, sigma_px) -> np.ndarray:
    """Brute-force spatially varying Gaussian scatter: the definition the fast blur approximates.

    Every source pixel q spreads its four channels over its neighbours with a 2-D kernel of standard
    deviation ``sigma_px[q]``: the sampled Gaussian truncated at ceil(3.5σ) px and normalised to
    sum 1 for σ ≥ √2 px; for σ < √2 px the identity blended with the √2 px Gaussian, weight σ²/2
    (so the variance is σ²; σ = 0 is the identity). Energy falling outside the image is reflected
    back (half-sample symmetric, OpenCV's BORDER_REFLECT), so the image sum is preserved exactly.
    For a constant σ ≥ √2 px this equals ``cv2.sepFilter2D`` with that kernel and BORDER_REFLECT.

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
    float64, O(H · W · (7σ_max + 1)²): meant for test images of a few thousand pixels.
    # NOTE: the paper does not say how blurs of about a pixel are sampled; below √2 px this family
    # is the one the fast stack represents exactly (the identity and its √2 px level).
    """
    src = as_xyzv(xyzv)
    S = _check_sigma_map(src, sigma_px)
    H, W = S.shape
    radius = int(math.ceil(_TRUNCATE_SIGMAS * max(float(S.max(initial=0.0)), _MIN_LEVEL_SIGMA_PX)))
    g, blend = _kernel_family(S.ravel(), radius)
    g = g.reshape(H, W, 2 * radius + 1)
    blend = blend.reshape(H, W)
    data = src.astype(np.float64).reshape(H * W, 4)
    out = np.zeros((H * W, 4), dtype=np.float64)
    rows = np.arange(H)
    cols = np.arange(W)
    for dy in range(-radius, radius + 1):
        ty = _reflect_index(rows + dy, H)
        gy = blend * g[:, :, dy + radius]
        for dx in range(-radius, radius + 1):
            wgt = gy * g[:, :, dx + radius]
            if dy == 0 and dx == 0:
                wgt = wgt + (1.0 - blend)
            wgt = wgt.ravel()
            if not wgt.any():
                continue
            tx = _reflect_index(cols + dx, W)
            target = (ty[:, None] * W + tx[None, :]).ravel()
            for c in range(4):
                out[:, c] += np.bincount(target, weights=wgt * data[:, c], minlength=H * W)
    return out.reshape(H, W, 4).astype(np.float32)


# --------------------------------------------------------------------------------------------------
# Spatially varying Gaussian scatter: fast stack
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Level:
    sigma_px: float  #: standard deviation of the level's kernel, full-resolution pixels
    res: int  #: pyramid resolution it is split and blurred at (pixel size 2^res)
    step_sigma: float  #: blur (res-r pixels) between it and the level below at the same resolution


@dataclass(frozen=True)
class _Plan:
    levels: tuple  #: _Level, ascending σ; levels[0] is the identity
    extra_sigma: tuple  #: per resolution r ≥ 1: blur (res-r px) of its result before going up


def _resample_variance_px2(res: int) -> float:
    """Variance (full-resolution px², per axis) added by going from ``res`` to ``res + 1`` and back.

    cv2.pyrDown (5-tap binomial [1 4 6 4 1]/16, then every other sample) spreads each source pixel
    with variance 1 of its own pixels, whatever its parity, and cv2.pyrUp's interpolation spreads
    each coarse pixel with variance 1 fine pixel: 4^res + 4^res in full-resolution pixels.
    """
    return 2.0 * 4.0**res


def _plan_levels(sigma_max_px: float, shape, level_ratio: float) -> _Plan:
    """The fast blur's stack and the pyramid resolution that runs each level.

    Levels: the identity, then √2 px · ρ^j up to exactly σ_max, ρ ≤ ``level_ratio``. A level opens
    the next coarser resolution r + 1 when its variance gap to the level below leaves room for the
    resampling plus at least _MIN_EXTRA_VAR coarse px² of blur there.
    """
    top = max(sigma_max_px, _MIN_LEVEL_SIGMA_PX)
    steps = int(math.ceil(math.log(top / _MIN_LEVEL_SIGMA_PX) / math.log(level_ratio) - 1e-9))
    ratio = (top / _MIN_LEVEL_SIGMA_PX) ** (1.0 / steps) if steps > 0 else 1.0
    ladder = [_MIN_LEVEL_SIGMA_PX * ratio**j for j in range(steps + 1)]
    max_res, (h, w) = 0, shape
    while min(h, w) >= 2 * _MIN_COARSE_SIZE_PX:
        h, w = (h + 1) // 2, (w + 1) // 2
        max_res += 1
    levels = [_Level(0.0, 0, 0.0)]
    extra = []
    for sigma in ladder:
        prev = levels[-1]
        r = prev.res
        v, v_prev = sigma * sigma, prev.sigma_px**2
        room = (v - v_prev - _resample_variance_px2(r)) / 4.0 ** (r + 1)
        if r < max_res and prev.sigma_px > 0.0 and room >= _MIN_EXTRA_VAR:
            extra.append(math.sqrt(room))
            levels.append(_Level(sigma, r + 1, 0.0))
        else:
            levels.append(_Level(sigma, r, math.sqrt(v - v_prev) / 2.0**r))
    return _Plan(tuple(levels), tuple(extra))


def _kernel_radius(sigma: float) -> int:
    return max(int(math.ceil(_TRUNCATE_SIGMAS * sigma)), 1)


def _blur_into(src: np.ndarray, sigma: float, dst: np.ndarray) -> np.ndarray:
    k = cv2.getGaussianKernel(2 * _kernel_radius(sigma) + 1, sigma, cv2.CV_32F)
    return cv2.sepFilter2D(src, -1, k, k, dst=dst, borderType=cv2.BORDER_REFLECT)


def _share_above(V: np.ndarray, v_lo: float, v_hi: float, dst: np.ndarray) -> np.ndarray:
    """clip((V − v_lo) / (v_hi − v_lo), 0, 1): the share of a pixel's energy that goes to levels
    above v_lo when its variance V is split between the levels at v_lo and v_hi."""
    scale = 1.0 / (v_hi - v_lo)
    cv2.addWeighted(V, scale, V, 0.0, -v_lo * scale, dst=dst)
    cv2.threshold(dst, 1.0, 0.0, cv2.THRESH_TRUNC, dst=dst)
    return cv2.threshold(dst, 0.0, 0.0, cv2.THRESH_TOZERO, dst=dst)[1]


def _strips(H: int, W: int, halo: int):
    """Row strips [y0, y1) with their haloed extents [ys, ye), ys even (pyramid alignment).

    Strips keep the working set of the many full-width passes in cache (about 16 MB of 4-channel
    float32 per buffer): measured here, a 4K add runs about twice as fast with its operands cached.
    """
    rows = max(2 * halo, 64, (_STRIP_BYTES // (16 * max(W, 1))) & ~1)
    if rows + 2 * halo >= H:
        yield 0, H, 0, H
        return
    for y0 in range(0, H, rows):
        y1 = min(H, y0 + rows)
        ys = max(0, y0 - halo) & ~1
        ye = min(H, y1 + halo)
        yield y0, y1, ys, ye


def _mirror_columns(a: np.ndarray, margin: int, width: int) -> None:
    """Fill the ``margin`` columns on each side of a[:, margin:margin + width] with its mirror image
    (half-sample symmetric, like BORDER_REFLECT), in place."""
    M = margin
    if M:
        a[:, :M] = a[:, 2 * M - 1 : M - 1 : -1]
        a[:, M + width :] = a[:, M + width - 1 : width - 1 : -1]


def _push_down(E, V, v_lo, v_hi, v_cap, margin, res, ws):
    """Energy above level v_lo (its share of the split between v_lo and v_hi), pyrDown'ed to the
    next resolution with its energy-weighted mean variance (each pixel counted as ≥ v_hi).

    The result covers the image extended by ``margin`` pixels of its mirror image on every side, so
    the coarse levels see the borders exactly as the reference does (energy reflected back,
    half-sample symmetric) and their own border handling stays in the margin. Row strips.
    Returns (E2, V2), or None when nothing is pushed.
    """
    H, W = V.shape
    M = margin
    Hc, Wc = H + 2 * M, W + 2 * M
    h2, w2 = (Hc + 1) // 2, (Wc + 1) // 2
    E2 = ws.get(("E2", res), (h2, w2, 4))  # these live through the coarser levels' work
    num = ws.get(("num", res), (h2, w2))
    den = ws.get(("den", res), (h2, w2))
    any_pushed = False
    for y0, y1, ys, ye in _strips(Hc, Wc, 4):
        n = ye - ys
        if ys >= M and ye <= M + H:  # rows inside the image
            Ev, Vv = E[ys - M : ye - M], V[ys - M : ye - M]
        else:  # rows reaching into the margin: mirror them
            rows = _reflect_index(np.arange(ys - M, ye - M), H)
            Ev, Vv = E[rows], V[rows]
        share = ws.get("push_share", (n, Wc))
        vn = ws.get("push_var", (n, Wc))
        w4 = ws.get("push_w4", (n, W, 4))
        pushed = ws.get("push_e", (n, Wc, 4))
        inner = slice(M, M + W)
        _share_above(Vv, v_lo, v_hi, dst=share[:, inner])
        any_pushed = any_pushed or cv2.countNonZero(share[:, inner]) > 0
        cv2.merge([share[:, inner]] * 4, dst=w4)
        cv2.multiply(Ev, w4, dst=pushed[:, inner])
        cv2.max(Vv, v_hi, dst=vn[:, inner])
        cv2.multiply(vn[:, inner], share[:, inner], dst=vn[:, inner])
        for arr in (share, vn, pushed):
            _mirror_columns(arr, M, W)
        c0, c1, cs = y0 // 2, (y1 + 1) // 2, ys // 2  # coarse rows kept, first coarse row
        nd = (n + 1) // 2
        down4 = ws.get("down4", (nd, w2, 4))
        down1 = ws.get("down1", (nd, w2))
        cv2.pyrDown(pushed, dst=down4, borderType=cv2.BORDER_REFLECT)
        np.copyto(E2[c0:c1], down4[c0 - cs : c1 - cs])
        cv2.pyrDown(vn, dst=down1, borderType=cv2.BORDER_REFLECT)
        np.copyto(num[c0:c1], down1[c0 - cs : c1 - cs])
        cv2.pyrDown(share, dst=down1, borderType=cv2.BORDER_REFLECT)
        np.copyto(den[c0:c1], down1[c0 - cs : c1 - cs])
    if not any_pushed:
        return None
    cv2.add(den, 1e-30, dst=den)  # blocks with nothing pushed: V2 = 0, clipped below
    V2 = cv2.divide(num, den, dst=num)
    cv2.max(V2, v_hi, dst=V2)
    cv2.min(V2, v_cap, dst=V2)
    return E2, V2


def _pyramid_margin(plan: _Plan, shape) -> int:
    """Mirror margin (even, px) that holds everything the coarse levels spread out of the image."""
    top = plan.levels[-1]
    reach = _TRUNCATE_SIGMAS * top.sigma_px + 4 * 2**top.res + 2
    margin = (int(math.ceil(reach)) + 1) & ~1
    return min(margin, min(shape) & ~1)


def _scatter(E: np.ndarray, V: np.ndarray, plan: _Plan, res: int, ws: _Workspace) -> np.ndarray:
    """Scatter of energy E (at resolution ``res``; V its variances, full-res px²) over the levels at
    this resolution and coarser ones. Returns a new array owned by the caller.

    Horner form: with a..b the levels at this resolution and C the upsampled coarser result,
    acc = X_a + G_a+1 ∗ (X_a+1 + … + G_b ∗ (X_b + C)), X_k = w_k · E and G_k the step blur between
    levels k − 1 and k, so the energy of level k meets the blurs below it: variance σ_k² in all.
    Runs in row strips with halos wide enough for every blur of the chain (the result is the same
    as on the whole image).
    """
    levels = plan.levels
    here = [i for i, lv in enumerate(levels) if lv.res == res]
    a, b = here[0], here[-1]
    var = [lv.sigma_px**2 for lv in levels]
    H, W = V.shape
    coarser = b + 1 < len(levels)
    extra = plan.extra_sigma[res - 1] if res > 0 else 0.0
    # Rows each strip needs beyond its own: every blur of the chain, plus pyrUp's reach (2 rows).
    halo = sum(_kernel_radius(levels[i].step_sigma) for i in here if i != a)
    halo += _kernel_radius(extra) if extra > 0.0 else 0
    halo = (halo + 4 + 1) & ~1
    strips = list(_strips(H, W, halo))
    span = max(ye - ys for _, _, ys, ye in strips)

    coarse, margin = None, 0
    if coarser:
        # Pass 1: push the energy bound for coarser levels down one resolution (at the finest
        # resolution onto a canvas with mirrored margins), then scatter it there.
        margin = _pyramid_margin(plan, (H, W)) if res == 0 else 0
        pushed = _push_down(E, V, var[b], var[b + 1], var[-1], margin, res, ws)
        if pushed is not None:
            coarse = _scatter(*pushed, plan, res + 1, ws)

    # Pass 2: the chain, top level first, strip by strip. Scratch is shared by all resolutions
    # (each uses it only while no other does).
    bufs = [ws.get("buf0", (span, W, 4)), ws.get("buf1", (span, W, 4))]
    w4 = ws.get("w4", (span, W, 4))
    planes = [ws.get(f"plane{k}", (span, W)) for k in range(3)]
    out = np.empty(E.shape, dtype=np.float32)
    for y0, y1, ys, ye in strips:
        n = ye - ys
        share_hi, share_lo, w = (p[:n] for p in planes)
        W4 = w4[:n]
        buf = [bufs[0][:n], bufs[1][:n]]
        Ev, Vv = E[ys:ye], V[ys:ye]
        acc = None
        if coarse is not None:
            # the coarse canvas rows and columns over this strip, with 2 of halo, upsampled
            M = margin
            h2, w2 = coarse.shape[:2]
            cs, ce = max(0, (ys + M) // 2 - 2), min(h2, (ye + M + 1) // 2 + 2)
            cc0, cc1 = max(0, M // 2 - 2), min(w2, (M + W + 1) // 2 + 2)
            size = (
                min(2 * (cc1 - cc0), W + 2 * M - 2 * cc0),
                min(2 * (ce - cs), H + 2 * M - 2 * cs),
            )
            up = ws.get("up", size[::-1] + (4,))
            cv2.pyrUp(coarse[cs:ce, cc0:cc1], dst=up, dstsize=size)
            r, c = ys + M - 2 * cs, M - 2 * cc0
            np.copyto(buf[0], up[r : r + n, c : c + W])
            acc = 0
        if coarser:
            _share_above(Vv, var[b], var[b + 1], dst=share_hi)
        for i in reversed(here):
            # weight of level i: share above level i − 1 minus share above level i
            has_hi, has_lo = i < b or coarser, i > a
            if has_lo:
                _share_above(Vv, var[i - 1], var[i], dst=share_lo)
            if has_lo and has_hi:
                weight = cv2.subtract(share_lo, share_hi, dst=w)
            elif has_lo:
                weight = share_lo
            elif has_hi:
                weight = cv2.subtract(1.0, share_hi, dst=w)
            else:
                weight = None
            if weight is not None:
                cv2.merge([weight] * 4, dst=W4)
            final = i == a and extra == 0.0
            if final:  # last term: write w · E + acc straight into the output rows
                r0, r1 = y0 - ys, y1 - ys
                rows = out[y0:y1]
                if weight is None:
                    np.copyto(rows, Ev[r0:r1])
                else:
                    cv2.multiply(Ev[r0:r1], W4[r0:r1], dst=rows)
                if acc is not None:
                    cv2.add(rows, buf[acc][r0:r1], dst=rows)
                break
            if acc is None:  # the first term: acc = w · E
                acc = 0
                if weight is None:
                    np.copyto(buf[acc], Ev)
                else:
                    cv2.multiply(Ev, W4, dst=buf[acc])
            elif weight is None:
                cv2.add(buf[acc], Ev, dst=buf[acc])
            else:
                cv2.accumulateProduct(Ev, W4, buf[acc])  # acc += w · E
            if i != a:
                _blur_into(buf[acc], levels[i].step_sigma, buf[1 - acc])
                acc = 1 - acc
            share_hi, share_lo = share_lo, share_hi
        if extra > 0.0:
            _blur_into(buf[acc], extra, buf[1 - acc])
            np.copyto(out[y0:y1], buf[1 - acc][y0 - ys : y1 - ys])
    return out


def blur_variable_gaussian(xyzv, sigma_px, *, level_ratio: float = LEVEL_RATIO) -> np.ndarray:
    """Fast spatially varying Gaussian scatter, approximating the brute-force reference.

    Parameters
    ----------
    xyzv : array_like, (H, W, 4)
        Not modified.
    sigma_px : array_like, (H, W)
        Per-pixel standard deviation in pixels, finite and ≥ 0.
    level_ratio : float
        Largest ratio of standard deviations between adjacent levels of the stack, in (1, 2].
        √2 (default) is the speed/accuracy balance; 2^(1/4) roughly halves the error and doubles the
        full-resolution work.

    Returns
    -------
    ndarray, float32 (H, W, 4)
        A new array; a copy of the input where σ is 0 everywhere.

    Notes
    -----
    Levels √2 px · ρ^j up to exactly σ_max, plus the identity. Each pixel's energy goes to the two
    levels whose variances bracket σ², linearly in variance, so the mixture's variance is exact
    (its tails are a little heavier than a Gaussian's: the error against the reference is largest
    beside strong edges). The sum over levels runs in Horner form, from the top level down, each
    step blurring the running sum by the difference between consecutive levels. A level whose
    variance exceeds the one below by the pyramid's resampling variance plus 0.25 coarse px² runs at
    half resolution (recursively): the energy bound for it is pushed through cv2.pyrDown together
    with its energy-weighted variance, on a canvas that mirrors the image across its borders, and
    comes back through cv2.pyrUp; both preserve sums, so the image sum is preserved (up to float32
    rounding) and borders behave as in the reference. Full-resolution work runs in row strips that
    stay in cache. Non-finite pixels are passed through and not spread.
    ``bench/detail_validation.py`` prints the error against the reference.
    """
    ratio = _number("level_ratio", level_ratio)
    if not 1.0 < ratio <= 2.0:
        raise ValueError(f"detail: level_ratio must be in (1, 2], got {level_ratio!r}")
    src = np.ascontiguousarray(as_xyzv(xyzv))
    S = _check_sigma_map(src, sigma_px)
    return _blur(src, S, ratio)


def _blur(src: np.ndarray, S: np.ndarray, level_ratio: float = LEVEL_RATIO, ws=None):
    """Fast blur of ``src`` by σ map S; S is overwritten only when a workspace ``ws`` is given.

    Non-finite pixels (NaN or ±inf in any channel) are passed through unchanged and not spread:
    a single NaN would otherwise turn every level it reaches into NaN.
    """
    sigma_max = cv2.minMaxLoc(S)[1] if S.size else 0.0
    if sigma_max <= 0.0:
        return src.copy()
    bad = None
    if not all(math.isfinite(v) for v in cv2.sumElems(src)):  # float64 sums: finite iff all are
        bad = ~np.isfinite(src).all(axis=2)
        original, src = src, np.where(bad[..., None], np.float32(0.0), src)
        S = np.where(bad, np.float32(0.0), S)
        ws = ws if ws is not None else _Workspace()
    plan = _plan_levels(float(sigma_max), S.shape, level_ratio)
    V = cv2.multiply(S, S, dst=S if ws is not None else None)
    out = _scatter(src, V, plan, 0, ws if ws is not None else _Workspace())
    if bad is not None:
        out[bad] = original[bad]
    return out


# --------------------------------------------------------------------------------------------------
# Stages and dispatcher
# --------------------------------------------------------------------------------------------------


def detail_Jensen2001(
    xyzv,
    *,
    fov_deg: float,
    sigma0_deg: float = SIGMA0_DEG,
    g_strong_decades_per_deg: float = G_STRONG_DECADES_PER_DEG,
    strength: float = 1.0,
) -> np.ndarray:
    """Loss of detail by the paper's gradient-driven spatially varying blur (Jensen et al. §3.2).

    Parameters
    ----------
    xyzv : array_like, (H, W, 4)
        Absolute XYZV (Y in cd/m², V in scotopic cd/m²). Not modified.
    fov_deg : float
        Horizontal field of view, degrees; with the width it sets pixels per degree
        (:func:`pixels_per_degree`), hence σ0 in pixels.
    sigma0_deg : float
        Largest blur σ0, degrees of visual angle; default :data:`SIGMA0_DEG` = 0.1113° (a
        full-contrast 4 cpd grating down to 2 % contrast).
    g_strong_decades_per_deg : float
        Gradient of log10 luminance (decades per degree) at and above which nothing is blurred;
        default :data:`G_STRONG_DECADES_PER_DEG`.
    strength : float
        0..1, multiplies σ; 0 is the identity.

    Returns
    -------
    ndarray, float32 (H, W, 4)
        X, Y, Z, V spread by the same per-pixel kernel; the image sum is preserved.

    Notes
    -----
    # NOTE: the paper's rule is applied to the gradient of log10 luminance per degree
    # (:func:`log_luminance_gradient`), scaled by (1 − s) and ``strength``; "blur each point with a
    # Gaussian psf" is implemented as a scatter (each point spreads its own energy), which conserves
    # the image's energy.

    Examples
    --------
    >>> img = grating_step_image()
    >>> out = detail_Jensen2001(img, fov_deg=20.0)
    >>> out.shape, out.dtype.name
    ((128, 512, 4), 'float32')
    """
    params = _check_params(fov_deg, sigma0_deg, g_strong_decades_per_deg, strength)
    src = np.ascontiguousarray(as_xyzv(xyzv))
    ws = _Workspace()
    return _blur(src, _sigma_map(src, *params, ws), LEVEL_RATIO, ws)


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
    # NOTE: goes beyond the paper, which promises that "the edges themselves are not blurred"
    # (Fig. 1) while its rule smears strong edges over a few pixels. Texture far from strong edges
    # (more than k · σ0) is blurred exactly as by :func:`detail_Jensen2001`.
    """
    params = _check_params(
        fov_deg, sigma0_deg, g_strong_decades_per_deg, strength, edge_clearance_sigmas
    )
    src = np.ascontiguousarray(as_xyzv(xyzv))
    ws = _Workspace()
    return _blur(src, _sigma_map(src, *params, ws), LEVEL_RATIO, ws)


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
        Passed on: ``sigma0_deg``, ``g_strong_decades_per_deg``, ``strength``, and for
        ``"edge-stopping"`` ``edge_clearance_sigmas``.

    Raises
    ------
    ValueError
        For an unknown method (the message lists the valid ones) or invalid parameters.
    """
    func = DETAIL_METHODS.get(method) if isinstance(method, str) else None
    if func is None:
        raise ValueError(
            f"detail: unknown method {method!r}; valid methods: {', '.join(sorted(DETAIL_METHODS))}"
        )
    allowed = [p for p in inspect.signature(func).parameters if p not in ("xyzv", "fov_deg")]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ValueError(
            f"detail: method {method!r} has no parameter {', '.join(unknown)}; "
            f"valid parameters: {', '.join(allowed)}"
        )
    return func(xyzv, fov_deg=fov_deg, **params)


# --------------------------------------------------------------------------------------------------
# Validation patterns and measurements (used by the tests and bench/detail_validation.py)
# --------------------------------------------------------------------------------------------------


def grating_step_image(
    *,
    width_px: int = 512,
    fov_deg: float = 20.0,
    Y_cd_m2: float = 1e-3,
    grating_cpd: float = ACUITY_GRATING_CPD,
    modulation: float = 0.2,
    step_ratio: float = 10.0,
    rows_per_pattern: int = 64,
) -> np.ndarray:
    """XYZV validation image: a grating of vertical bars above a vertical step, both at ``Y_cd_m2``.

    Rows [0, rows_per_pattern): Y = Y0 · (1 + m sin(2π x / period)), period = ppd / grating_cpd px.
    Rows [rows_per_pattern, 2 · rows_per_pattern): Y = Y0 left of column width/2, step_ratio · Y0
    from it on (a sampled step: 10-90 % width 0.8 px). X, Z = 0.95, 1.09 · Y and V = 2.3 · Y.
    """
    ppd = pixels_per_degree(width_px, fov_deg)
    x = np.arange(width_px, dtype=np.float64)
    grating = Y_cd_m2 * (1.0 + modulation * np.sin(2.0 * np.pi * grating_cpd * x / ppd))
    step = np.where(x >= width_px // 2, step_ratio * Y_cd_m2, Y_cd_m2)
    Y = np.concatenate(
        [
            np.repeat(grating[None, :], rows_per_pattern, axis=0),
            np.repeat(step[None, :], rows_per_pattern, axis=0),
        ]
    )
    return np.stack([0.95 * Y, Y, 1.09 * Y, 2.3 * Y], axis=-1).astype(np.float32)


def grating_contrast(profile, period_px: float) -> float:
    """Michelson contrast (amplitude / mean) of the sinusoid of ``period_px`` in a 1-D profile.

    Least-squares fit of c + a sin + b cos (use a window of whole periods).

    Examples
    --------
    >>> x = np.arange(60)
    >>> round(grating_contrast(5 + np.sin(2 * np.pi * x / 6.0), 6.0), 6)
    0.2
    """
    p = np.asarray(profile, dtype=np.float64)
    x = np.arange(p.size, dtype=np.float64)
    phase = 2.0 * np.pi * x / period_px
    A = np.stack([np.ones_like(x), np.sin(phase), np.cos(phase)], axis=1)
    c, a, b = np.linalg.lstsq(A, p, rcond=None)[0]
    return float(math.hypot(a, b) / c)


def edge_width_10_90_px(profile, *, plateau_px: int = 16) -> float:
    """10-90 % width (pixels) of a rising edge in a 1-D profile, interpolating linearly.

    The low and high levels are the means of the first and last ``plateau_px`` samples.

    Examples
    --------
    >>> round(edge_width_10_90_px([1.0] * 20 + [10.0] * 20), 3)
    0.8
    """
    p = np.asarray(profile, dtype=np.float64)
    lo, hi = p[:plateau_px].mean(), p[-plateau_px:].mean()
    if not hi > lo:
        raise ValueError("edge_width_10_90_px: the profile does not rise")

    def crossing(level):
        i = int(np.argmax(p >= level))  # first sample at or above the level
        if i == 0:
            return 0.0
        return (i - 1) + (level - p[i - 1]) / (p[i] - p[i - 1])

    return float(crossing(lo + 0.9 * (hi - lo)) - crossing(lo + 0.1 * (hi - lo)))
