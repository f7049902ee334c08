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

from ._common import as_xyzv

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

    Returns
    -------
    ndarray, float32 (H, W, 4)
        Shifted X, Y, Z; V passes through unchanged.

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
    X = src[..., 0].astype(np.float64)
    Y = src[..., 1].astype(np.float64)
    Z = src[..., 2].astype(np.float64)
    V = src[..., 3].astype(np.float64)

    s = mesopic_weight_Jensen2001(Y).astype(np.float64)
    w = strength * (1.0 - s)  # weight of the scotopic (blue) component; paper: 1 − s

    W = X + Y + Z
    ok = W > 0
    safeW = np.where(ok, W, 1.0)
    x = np.where(ok, X / safeW, xb)
    y = np.where(ok, Y / safeW, yb)
    x = w * xb + (1.0 - w) * x
    y = w * yb + (1.0 - w) * y
    Yn = w * SCOTOPIC_TO_PHOTOPIC_Y * V + (1.0 - w) * Y
    # y > 0 always here: it blends yb > 0 with an input y that is either yb or Y/W (Y > 0 needed
    # for w < 1 wherever s > 0; where Y ≤ 0, s = 0 and y = w·yb + (1 − w)·y_in).
    y = np.where(y > 1e-12, y, yb)
    Xn = x * Yn / y
    Zn = (1.0 - x - y) * Yn / y

    out = np.empty(src.shape, dtype=np.float32)
    out[..., 0] = Xn
    out[..., 1] = Yn
    out[..., 2] = Zn
    out[..., 3] = V
    return out
