"""Build ``data/cmfs_10nm.csv`` and ``data/solar_astmg173_etr_10nm.csv``.

Averages, into nightpipe's 40 bands of 10 nm from 380 to 780 nm, the tabulated
functions shipped with colour-science 0.4.7:

- CIE 1931 2° colour-matching functions x̄, ȳ, z̄
  (``colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]``, 360-830 nm, 1 nm);
- CIE 1951 scotopic luminous efficiency V′
  (``colour.colorimetry.SDS_LEFS_SCOTOPIC["CIE 1951 Scotopic Standard Observer"]``, 380-780 nm, 1 nm);
- ASTM G-173-03 extraterrestrial (ETR) solar spectral irradiance
  (``colour.plotting.datasets.SD_ASTMG173_ETR``, 280-4000 nm, 0.5-5 nm steps), W m⁻² nm⁻¹.

Each band value is the exact integral of the piecewise-linear interpolant of the tabulated
samples over [lo, hi], divided by the band width (a box-filter average), so that
Σ value·Δλ equals the tabulated function's integral over 380-780 nm and the Fraunhofer lines of
the solar spectrum are averaged, not aliased.

Run once (colour-science is imported only here, never at run time)::

    .venv/bin/python data/build/build_spectra.py
"""

from __future__ import annotations

import pathlib
import warnings

import numpy as np

DATA_DIR = pathlib.Path(__file__).resolve().parents[1]
EDGES_NM = np.arange(380.0, 781.0, 10.0)  # 41 band edges, 380..780 nm


def band_average(wavelength_nm: np.ndarray, values: np.ndarray, edges_nm: np.ndarray) -> np.ndarray:
    """Box-filter average of a piecewise-linear tabulated function over each band.

    Parameters
    ----------
    wavelength_nm : (N,) increasing sample wavelengths (need not be uniform).
    values : (N,) or (N, C) samples.
    edges_nm : (B + 1,) band edges inside the tabulated range.

    Returns
    -------
    (B,) or (B, C) band averages.
    """
    w = np.asarray(wavelength_nm, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    if edges_nm[0] < w[0] or edges_nm[-1] > w[-1]:
        raise ValueError(f"band edges {edges_nm[0]}-{edges_nm[-1]} nm outside table {w[0]}-{w[-1]} nm")
    # Insert the edges as extra nodes (linear interpolation), then integrate by trapezoids:
    # exact for the piecewise-linear interpolant.
    grid = np.union1d(w, edges_nm)
    vg = np.stack([np.interp(grid, w, v[:, c]) for c in range(v.shape[1])], axis=1)
    cum = np.concatenate([[np.zeros(v.shape[1])],
                          np.cumsum(0.5 * (vg[1:] + vg[:-1]) * np.diff(grid)[:, None], axis=0)])
    at_edges = cum[np.searchsorted(grid, edges_nm)]
    out = np.diff(at_edges, axis=0) / np.diff(edges_nm)[:, None]
    return out[:, 0] if np.asarray(values).ndim == 1 else out


def main() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import colour
        from colour.plotting.datasets import SD_ASTMG173_ETR

    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    vp = colour.colorimetry.SDS_LEFS_SCOTOPIC["CIE 1951 Scotopic Standard Observer"]
    xyz = band_average(cmfs.wavelengths, cmfs.values, EDGES_NM)
    v = band_average(vp.wavelengths, vp.values, EDGES_NM)
    lo, hi = EDGES_NM[:-1], EDGES_NM[1:]
    centre = 0.5 * (lo + hi)

    header = (
        "# CIE 1931 2-degree CMFs and CIE 1951 scotopic V' box-averaged over each 10 nm band [lo, hi]\n"
        "# source: colour-science 0.4.7 MSDS_CMFS['CIE 1931 2 Degree Standard Observer'],"
        " SDS_LEFS_SCOTOPIC['CIE 1951 Scotopic Standard Observer'] (1 nm tables)\n"
        "# built by data/build/build_spectra.py; dimensionless\n"
        "lo_nm,hi_nm,centre_nm,xbar,ybar,zbar,vprime\n"
    )
    rows = [f"{a:.0f},{b:.0f},{c:.1f},{x:.9e},{y:.9e},{z:.9e},{s:.9e}"
            for a, b, c, (x, y, z), s in zip(lo, hi, centre, xyz, v)]
    (DATA_DIR / "cmfs_10nm.csv").write_text(header + "\n".join(rows) + "\n", encoding="utf-8")

    sd = SD_ASTMG173_ETR
    e = band_average(sd.wavelengths, sd.values, EDGES_NM)
    total = float(np.trapezoid(sd.values, sd.wavelengths))
    header = (
        "# ASTM G-173-03 extraterrestrial (ETR) solar spectral irradiance at 1 au, box-averaged into 10 nm bands\n"
        "# source: colour-science 0.4.7 colour.plotting.datasets.SD_ASTMG173_ETR (280-4000 nm)\n"
        f"# table integral 280-4000 nm = {total:.3f} W m-2; 380-780 nm = {float(np.sum(e) * 10.0):.3f} W m-2\n"
        "# built by data/build/build_spectra.py; irradiance in W m-2 nm-1\n"
        "lo_nm,hi_nm,centre_nm,irradiance_W_m2_nm\n"
    )
    rows = [f"{a:.0f},{b:.0f},{c:.1f},{x:.9e}" for a, b, c, x in zip(lo, hi, centre, e)]
    (DATA_DIR / "solar_astmg173_etr_10nm.csv").write_text(header + "\n".join(rows) + "\n", encoding="utf-8")
    print(f"wrote cmfs_10nm.csv (sum ybar*10 = {xyz[:, 1].sum() * 10:.4f} nm) and "
          f"solar_astmg173_etr_10nm.csv (380-780 nm: {e.sum() * 10:.3f} W/m2 of {total:.3f})")


if __name__ == "__main__":
    main()
