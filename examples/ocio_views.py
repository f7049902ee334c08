"""Render the README's OCIO picture: one night test scene through every view of the config.

    python examples/ocio_views.py OUT_DIR [--config ocio_config/config.ocio] [--display "sRGB - Display"]

Makes a small synthetic XYZV scene in absolute units (a moonlit landscape: a sky and a ground
gradient around 1e-3..2e-2 cd/m², a row of colour patches from 1e-3 to 1 cd/m²), applies the
``Standard (un-adapted)`` view and each ``Night - ...`` view of the nightpipe OCIO config with
PyOpenColorIO, and writes ``OUT_DIR/ocio_views.png``: a contact strip, one labelled panel per view,
left to right in the config's view order. The scene has no V channel, as a DCC would see it: the
views estimate V from XYZ, like ``nightpipe grade`` does for such inputs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from nightpipe import color
from nightpipe import ocio_build as ob

PANEL_W, PANEL_H, LABEL_H = 256, 160, 22
#: Patch colours (linear Rec.709) and the luminances (cd/m²) of the patch columns.
PATCH_RGB = [(0.9, 0.15, 0.1), (0.2, 0.7, 0.15), (0.15, 0.25, 0.9), (0.9, 0.8, 0.2), (0.8, 0.55, 0.4),
             (1.0, 1.0, 1.0)]
PATCH_NITS = [1e-3, 1e-2, 1e-1, 1.0]


def night_scene(width: int = PANEL_W, height: int = PANEL_H) -> np.ndarray:
    """The test scene as absolute XYZ (height, width, 3), float32, Y in cd/m²."""
    to_xyz = color.rgb_to_xyz_matrix("Linear Rec.709 (sRGB)")
    xyz = np.zeros((height, width, 3), np.float64)
    yy, xx = np.mgrid[0:height, 0:width] / np.array([height - 1, width - 1])[:, None, None]
    horizon = 0.45 + 0.08 * np.sin(6.0 * xx)
    sky = yy < horizon
    # Sky: moonlit blue-grey, brighter toward the horizon (1e-3 → 4e-3 cd/m²).
    sky_Y = 1e-3 * 4.0 ** (yy / horizon)
    sky_rgb = np.array([0.55, 0.65, 1.0])
    # Ground: olive-brown, darker toward the viewer (2e-2 → 5e-3 cd/m²).
    ground_Y = 2e-2 * 0.25 ** np.clip((yy - horizon) / (1 - horizon), 0, 1)
    ground_rgb = np.array([0.5, 0.45, 0.3])
    for mask, Y, rgb in ((sky, sky_Y, sky_rgb), (~sky, ground_Y, ground_rgb)):
        c = to_xyz @ rgb
        xyz[mask] = (c / c[1])[None, :] * Y[mask][:, None]
    # Patches: rows = colours, columns = luminances, in the ground's lower part.
    n_r, n_c = len(PATCH_RGB), len(PATCH_NITS)
    ph, pw = 10, 26
    y0, x0 = height - n_r * (ph + 2) - 4, width - n_c * (pw + 3) - 6
    for i, rgb in enumerate(PATCH_RGB):
        c = to_xyz @ np.asarray(rgb)
        for j, nits in enumerate(PATCH_NITS):
            ys, xs = y0 + i * (ph + 2), x0 + j * (pw + 3)
            xyz[ys:ys + ph, xs:xs + pw] = (c / c[1]) * nits
    return xyz.astype(np.float32)


def contact_strip(panels: list[np.ndarray], labels: list[str]) -> np.ndarray:
    """Panels side by side, each with its label below (rendered by OIIO when a font is found)."""
    import OpenImageIO as oiio

    h, w, _ = panels[0].shape
    gap = 4
    W = len(panels) * w + (len(panels) + 1) * gap
    H = h + LABEL_H + 2 * gap
    strip = oiio.ImageBuf(oiio.ImageSpec(W, H, 3, "float"))
    oiio.ImageBufAlgo.fill(strip, [0.12, 0.12, 0.12])
    for k, (p, text) in enumerate(zip(panels, labels)):
        x = gap + k * (w + gap)
        tile = oiio.ImageBuf(oiio.ImageSpec(w, h, 3, "float"))
        tile.set_pixels(oiio.ROI(), np.ascontiguousarray(p, dtype=np.float32))
        oiio.ImageBufAlgo.paste(strip, x, gap, 0, 0, tile)
        ok = oiio.ImageBufAlgo.render_text(strip, x + 4, gap + h + LABEL_H - 6, text, 14, "DroidSans",
                                           [0.9, 0.9, 0.9])
        if not ok:  # no font: the order is listed in docs/ocio.md
            oiio.geterror()
    return strip.get_pixels(oiio.FLOAT)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out_dir")
    ap.add_argument("--config", default=str(ob.default_config_path()))
    ap.add_argument("--display", default="sRGB - Display")
    args = ap.parse_args(argv)

    import OpenImageIO as oiio

    cfg = ob.load_config(args.config)
    scene = night_scene()
    views = [v for v in cfg.getViews(args.display)
             if v == ob.STANDARD_VIEW or v.startswith(ob.NIGHT_VIEW + " - ")]
    panels = [np.clip(ob.apply_display_view(scene, args.display, v, config=cfg), 0.0, 1.0) for v in views]
    strip = contact_strip(panels, views)
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "ocio_views.png"
    buf = oiio.ImageBuf(oiio.ImageSpec(strip.shape[1], strip.shape[0], 3, "uint8"))
    buf.set_pixels(oiio.ROI(), strip)
    # The strip holds display code values already: write them as they are (no colour conversion).
    if not buf.write(str(path)):
        print(f"ocio_views: error: cannot write {path}: {buf.geterror()}", file=sys.stderr)
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
