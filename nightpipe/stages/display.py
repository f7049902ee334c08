"""Display encoding and viewing-condition gamma — Jensen et al. 2001 §3.5, through OpenColorIO.

Input: display-relative XYZ (the output of :func:`nightpipe.stages.ward.tonemap_Ward1994`; Y = 1 is
the display's white), in the absolute-XYZ white convention of :mod:`nightpipe.color` (equal-energy
white). Output: display code values 0..1 (H, W, 3), encoded by OCIO's built-in display transforms.

Steps, in this order:

1. Bradford adaptation E → D65 (:data:`nightpipe.color.M_XYZ_E_TO_D65`): the display connection space.
2. Viewing-condition gamma (§3.5): display-linear RGB (the display's own primaries), negatives
   clamped, each channel raised to ``gamma``. Jensen et al. cite Jones et al. and Bartleson &
   Breneman: the preferred tone-reproduction gamma rises with the medium's dynamic range, "from
   about 1.1 for the print to about 1.5 for the projected transparency".
3. OCIO built-in ``DISPLAY - CIE-XYZ-D65_to_<display>`` (sRGB piecewise, Rec.1886 gamma 2.4 with
   Rec.709 primaries, Apple Display P3).

The same steps are what :mod:`nightpipe.ocio_build` bakes into the config's views.
"""

from __future__ import annotations

import functools

import numpy as np

from .. import color
from ._common import as_xyzv

__all__ = [
    "DISPLAYS",
    "GAMMA_PRESETS",
    "resolve_gamma",
    "display_processor",
    "display_encode",
]

#: Display name → (OCIO built-in display transform, linear primaries of the display).
DISPLAYS: dict[str, tuple[str, str]] = {
    "sRGB": ("DISPLAY - CIE-XYZ-D65_to_sRGB", "Linear Rec.709 (sRGB)"),
    "Rec.1886": ("DISPLAY - CIE-XYZ-D65_to_REC.1886-REC.709", "Linear Rec.709 (sRGB)"),
    "Display P3": ("DISPLAY - CIE-XYZ-D65_to_DisplayP3", "Linear P3-D65"),
}
_DISPLAY_ALIASES = {
    "srgb": "sRGB",
    "rec.1886": "Rec.1886",
    "rec1886": "Rec.1886",
    "rec709": "Rec.1886",
    "rec.709": "Rec.1886",
    "bt1886": "Rec.1886",
    "display p3": "Display P3",
    "displayp3": "Display P3",
    "p3": "Display P3",
}

#: Viewing-condition gamma presets (§3.5). ``backlit`` lies between the paper's two end points
#: (Jones et al. rank it between print and projection); 1.3 is our midpoint, not a measured value.
GAMMA_PRESETS: dict[str, float] = {
    "none": 1.0,
    "print": 1.1,
    "backlit": 1.3,
    "projected": 1.5,
}


def resolve_display(name: str) -> str:
    """Canonical display name (``sRGB``, ``Rec.1886``, ``Display P3``); ValueError lists them."""
    if name in DISPLAYS:
        return name
    key = str(name).strip().lower()
    if key in _DISPLAY_ALIASES:
        return _DISPLAY_ALIASES[key]
    raise ValueError(f"unknown display {name!r}; valid displays: {', '.join(DISPLAYS)}")


def resolve_gamma(gamma) -> float:
    """A viewing gamma from a number or a preset name (:data:`GAMMA_PRESETS`)."""
    if isinstance(gamma, str):
        key = gamma.strip().lower()
        if key in GAMMA_PRESETS:
            return GAMMA_PRESETS[key]
        try:
            gamma = float(key)
        except ValueError:
            raise ValueError(
                f"unknown viewing gamma {gamma!r}; use a number or one of {', '.join(GAMMA_PRESETS)}"
            ) from None
    g = float(gamma)
    if not (0.5 <= g <= 3.0):
        raise ValueError(f"viewing gamma must be between 0.5 and 3.0, got {g}")
    return g


def display_transform(display: str = "sRGB", gamma: float = 1.0):
    """The OCIO transform (a GroupTransform) from display-relative absolute-XYZ to display code values."""
    import PyOpenColorIO as ocio

    builtin, primaries = DISPLAYS[resolve_display(display)]
    g = resolve_gamma(gamma)

    def mat(M):
        m44 = np.eye(4)
        m44[:3, :3] = M
        return ocio.MatrixTransform(matrix=[float(v) for v in m44.reshape(-1)])

    group = ocio.GroupTransform()
    if g == 1.0:
        group.appendTransform(mat(color.M_XYZ_E_TO_D65))
    else:
        to_rgb = color.xyz_to_rgb_matrix(primaries)  # absolute XYZ (E white) → display-linear RGB
        rgb_to_d65 = color.M_XYZ_E_TO_D65 @ color.rgb_to_xyz_matrix(primaries)
        group.appendTransform(mat(to_rgb))
        group.appendTransform(
            ocio.ExponentTransform(
                value=[g, g, g, 1.0], negativeStyle=ocio.NEGATIVE_CLAMP
            )
        )
        group.appendTransform(mat(rgb_to_d65))
    group.appendTransform(ocio.BuiltinTransform(builtin))
    return group


@functools.lru_cache(maxsize=32)
def display_processor(display: str = "sRGB", gamma: float = 1.0):
    """A cached OCIO CPU processor (float32) for :func:`display_transform`."""
    import PyOpenColorIO as ocio

    cfg = ocio.Config.CreateRaw()
    proc = cfg.getProcessor(display_transform(display, gamma))
    return proc.getOptimizedCPUProcessor(
        ocio.BIT_DEPTH_F32, ocio.BIT_DEPTH_F32, ocio.OPTIMIZATION_DEFAULT
    )


def display_encode(xyzv, *, display: str = "sRGB", gamma: float | str = 1.0) -> np.ndarray:
    """Encode display-relative XYZ(V) for a display, with the §3.5 viewing gamma.

    Parameters
    ----------
    xyzv : array_like, (H, W, 4)
        Display-relative XYZV (Y = 1 is display white); V is ignored. Not modified.
    display : str
        ``"sRGB"`` (default), ``"Rec.1886"`` or ``"Display P3"``.
    gamma : float or str
        Viewing-condition gamma or a preset: ``none`` 1.0 (default), ``print`` 1.1,
        ``backlit`` 1.3, ``projected`` 1.5.

    Returns
    -------
    ndarray, float32 (H, W, 3)
        Display code values, clipped to [0, 1].
    """
    src = as_xyzv(xyzv)
    g = resolve_gamma(gamma)
    proc = display_processor(resolve_display(display), g)
    rgb = np.array(src[..., :3], dtype=np.float32, order="C")  # a copy: OCIO works in place
    np.nan_to_num(rgb, copy=False, nan=0.0, posinf=1e30, neginf=-1e30)
    _apply_parallel(proc, rgb)
    np.clip(rgb, 0.0, 1.0, out=rgb)
    return rgb


def _apply_parallel(proc, rgb: np.ndarray, min_rows: int = 256) -> None:
    """Apply an OCIO CPU processor in place, split into row bands over two threads."""
    H = rgb.shape[0]
    if H < 2 * min_rows:
        proc.applyRGB(rgb)
        return
    from concurrent.futures import ThreadPoolExecutor

    bands = np.array_split(np.arange(H), 2)
    with ThreadPoolExecutor(max_workers=2) as ex:
        list(ex.map(lambda idx: proc.applyRGB(rgb[idx[0] : idx[-1] + 1]), bands))
