"""Mesopic blue shift — Jensen et al. 2001, §3.1.

Reference: H. W. Jensen, F. Durand, M. M. Stark, S. Premoze, J. Dorsey, P. Shirley, "A
Physically-Based Night Sky Model", SIGGRAPH 2001, §3.1 (the scotopic/mesopic hue shift).

With Y the photopic luminance in cd/m² and V the scotopic luminance:

    s = 0                                   if log10 Y < −2
    s = 3u² − 2u³,  u = (log10 Y + 2) / 2.6   if −2 ≤ log10 Y ≤ 0.6
    s = 1                                   otherwise
    x ← (1 − s) x_b + s x,   y ← (1 − s) y_b + s y,   (x_b, y_b) = (0.25, 0.25)
    Y ← 0.4468 (1 − s) V + s Y
    X = x Y / y,   Z = X / x − X − Y

``s`` is 1 for photopic pixels (no change) and 0 for fully scotopic ones (the blue-grey of night).
"""

from __future__ import annotations

import numpy as np

from ._common import as_xyzv, check_out

__all__ = [
    "LOG10_Y_SCOTOPIC",
    "LOG10_Y_PHOTOPIC",
    "SCOTOPIC_TO_PHOTOPIC_Y",
    "XY_NIGHT_BLUE",
    "mesopic_weight_Jensen2001",
    "blueshift_Jensen2001",
]

#: log10 of the luminance (cd/m²) below which vision is taken as fully scotopic (paper §3.1).
LOG10_Y_SCOTOPIC = -2.0
#: log10 of the luminance (cd/m²) above which vision is taken as fully photopic (−2 + 2.6, §3.1).
LOG10_Y_PHOTOPIC = 0.6
#: The paper's factor taking scotopic luminance V to the displayed Y of a scotopic pixel (§3.1).
SCOTOPIC_TO_PHOTOPIC_Y = 0.4468
#: Chromaticity (x, y) of the night "blue" the scotopic pixels shift to (§3.1, after Hunt).
XY_NIGHT_BLUE = (0.25, 0.25)


def mesopic_weight_Jensen2001(Y_cd_m2) -> np.ndarray:
    """The photopic weight s(Y) of §3.1: 0 below 0.01 cd/m², 1 above 10^0.6 ≈ 3.98 cd/m².

    Zero, negative and NaN luminances give s = 0 (treated as scotopic; they carry no colour).

    Examples
    --------
    >>> float(mesopic_weight_Jensen2001(1e-3)), float(mesopic_weight_Jensen2001(10.0))
    (0.0, 1.0)
    >>> round(float(mesopic_weight_Jensen2001(0.1)), 6)   # u = 1/2.6
    0.329995
    """
    Y = np.asarray(Y_cd_m2, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        logY = np.log10(np.where(Y > 0, Y, np.nan))
    u = np.clip((logY - LOG10_Y_SCOTOPIC) / (LOG10_Y_PHOTOPIC - LOG10_Y_SCOTOPIC), 0.0, 1.0)
    s = u * u * (3.0 - 2.0 * u)
    return np.nan_to_num(s, nan=0.0).astype(np.float32)


def blueshift_Jensen2001(
    xyzv,
    *,
    strength: float = 1.0,
    xb: float = XY_NIGHT_BLUE[0],
    yb: float = XY_NIGHT_BLUE[1],
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Apply the mesopic blue shift of Jensen et al. 2001 §3.1 to an XYZV image.

    Parameters
    ----------
    xyzv : array_like, (H, W, 4)
        Absolute XYZV (Y in cd/m², V in scotopic cd/m²). Not modified.
    strength : float
        0..1. 1 is the paper's effect; 0 is the identity. The paper's per-pixel weight ``1 − s`` is
        multiplied by ``strength`` (Stellarium's users call the full effect "acid blue").
    xb, yb : float
        Chromaticity of the scotopic blue, default (0.25, 0.25) (§3.1).
    out : ndarray, optional
        float32 C-contiguous array of the input's shape to write the result into (it may be the
        input itself: each band of rows is read before it is written); default a new array.

    Returns
    -------
    ndarray, float32 (H, W, 4)
        ``out`` if given. Shifted X, Y, Z; V passes through unchanged.

    Notes
    -----
    Pixels with X + Y + Z ≤ 0 have no chromaticity: they take (xb, yb) as their input
    chromaticity, so a black or negative pixel gives a finite result (Y from V alone).
    # NOTE: ``strength`` is not in the paper; at strength = 1 the result is the paper's exactly.
    """
    if not 0.0 <= strength <= 1.0:
        raise ValueError(f"blueshift: strength must be in [0, 1], got {strength}")
    if not (0.0 < xb < 1.0 and 0.0 < yb < 1.0 and xb + yb < 1.0):
        raise ValueError(f"blueshift: (xb, yb) = ({xb}, {yb}) is not a valid chromaticity")
    src = as_xyzv(xyzv)
    if out is None:
        out = np.empty(src.shape, dtype=np.float32)
    else:
        check_out(out, src.shape)
    _parallel_rows(lambda a, b: _blueshift_rows(src[a:b], out[a:b], strength, xb, yb), src.shape[0],
                   src.shape[1])
    return out


def _blueshift_rows(src: np.ndarray, out: np.ndarray, strength: float, xb: float, yb: float) -> None:
    """The §3.1 shift for a band of rows, in float32 with in-place ufuncs (no float64 copies)."""
    f32 = np.float32
    X, Y, Z, V = (np.ascontiguousarray(src[..., i]) for i in range(4))
    # w = strength · (1 − s), s the smoothstep of u = (log10 Y + 2) / 2.6 clipped to [0, 1].
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.log10(Y)
    u -= f32(LOG10_Y_SCOTOPIC)
    u *= f32(1.0 / (LOG10_Y_PHOTOPIC - LOG10_Y_SCOTOPIC))
    np.nan_to_num(u, copy=False, nan=0.0, neginf=0.0)  # Y ≤ 0 or NaN → scotopic
    np.clip(u, f32(0.0), f32(1.0), out=u)
    w = u * u
    w *= f32(3.0) - f32(2.0) * u  # s
    w *= f32(-strength)
    w += f32(strength)  # w = strength (1 − s)
    one_w = f32(1.0) - w
    # Input chromaticity; pixels with X + Y + Z ≤ 0 take (xb, yb).
    W = X + Y
    W += Z
    ok = W > 0
    np.divide(f32(1.0), W, out=W, where=ok)
    x = np.where(ok, X * W, f32(xb))
    y = np.where(ok, Y * W, f32(yb))
    zb = 1.0 - xb - yb
    z = np.where(ok, Z * W, f32(zb))  # blended directly: Z = r − X − Y would cancel in float32
    # Blend toward (xb, yb) and mix Y with the scaled scotopic luminance.
    x *= one_w
    x += w * f32(xb)
    y *= one_w
    y += w * f32(yb)
    z *= one_w
    z += w * f32(zb)
    Yn = Y * one_w
    Yn += w * (f32(SCOTOPIC_TO_PHOTOPIC_Y) * V)
    # y > 0: it blends yb > 0 with either yb or Y/W ≥ 0; guard round-off at tiny weights.
    np.maximum(y, f32(1e-12), out=y)
    r = Yn / y  # X + Y + Z of the output
    out[..., 0] = x * r
    out[..., 1] = Yn
    out[..., 2] = z * r
    out[..., 3] = V


#: Pixels per band of the row-parallel loop: a band's dozen float32 temporaries stay in the CPU's
#: cache (measured on a 4K frame: 16-32 rows of 3840 px run 2× faster than quarter-frame bands).
_BAND_PX = 2**16


def _parallel_rows(fn, n_rows: int, n_cols: int = 1) -> None:
    """Run ``fn(start, stop)`` over bands of about _BAND_PX pixels on two threads (numpy's ufuncs
    release the GIL). The result does not depend on the banding: the arithmetic is per pixel."""
    rows = max(1, _BAND_PX // max(1, n_cols))
    if n_rows <= rows:
        fn(0, n_rows)
        return
    from concurrent.futures import ThreadPoolExecutor

    cuts = list(range(0, n_rows, rows)) + [n_rows]
    with ThreadPoolExecutor(max_workers=2) as ex:
        list(ex.map(lambda ab: fn(*ab), zip(cuts[:-1], cuts[1:])))
