"""Build ``data/stars_xhip_v8.npz`` from d3-celestial's ``stars.8.json``.

Source: npm package ``d3-celestial`` 0.7.35 (BSD-3-Clause, © 2015 Olaf Frohn), file
``package/data/stars.8.json``: GeoJSON of the 41,411 Hipparcos stars to V = 8 taken from XHIP
(Anderson & Francis 2012, Astronomy Letters 38, 331). Each feature has ``id`` (HIP number),
``properties.mag`` (Johnson V), ``properties.bv`` (B−V as a string, empty when unknown) and
``geometry.coordinates`` = [lon, lat] in degrees with lon in −180..180: RA = lon mod 360,
Dec = lat (ICRS/J2000, epoch J2000 per d3-celestial's readme).

Get it and run::

    cd /tmp && npm pack d3-celestial@0.7.35 && tar xzf d3-celestial-0.7.35.tgz
    .venv/bin/python data/build/build_stars.py /tmp/package/data/stars.8.json

Output arrays (sorted by V, brightest first, so a magnitude cut is a prefix):
``hip`` int32, ``ra_deg`` float64, ``dec_deg`` float64, ``vmag`` float32, ``bv`` float32,
``bv_filled`` bool (True where B−V was missing and has been filled with the median B−V of the
catalogue stars within ±0.25 mag of the star's V).
"""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np

DATA_DIR = pathlib.Path(__file__).resolve().parents[1]
OUT = DATA_DIR / "stars_xhip_v8.npz"


def convert(src: pathlib.Path) -> dict:
    features = json.loads(src.read_text(encoding="utf-8"))["features"]
    hip = np.array([int(f["id"]) for f in features], dtype=np.int64)
    vmag = np.array([float(f["properties"]["mag"]) for f in features], dtype=np.float64)
    bv_raw = [str(f["properties"].get("bv", "")).strip() for f in features]
    bv = np.array([float(s) if s else np.nan for s in bv_raw], dtype=np.float64)
    lon = np.array([float(f["geometry"]["coordinates"][0]) for f in features])
    lat = np.array([float(f["geometry"]["coordinates"][1]) for f in features])
    if len(np.unique(hip)) != len(hip):
        raise ValueError("duplicate HIP numbers")
    filled = np.isnan(bv)
    for i in np.flatnonzero(filled):
        near = (~filled) & (np.abs(vmag - vmag[i]) <= 0.25)
        bv[i] = np.median(bv[near])
    order = np.lexsort((hip, vmag))
    return {
        "hip": hip[order].astype(np.int32),
        "ra_deg": np.mod(lon[order], 360.0),
        "dec_deg": lat[order],
        "vmag": vmag[order].astype(np.float32),
        "bv": bv[order].astype(np.float32),
        "bv_filled": filled[order],
    }


def main(argv: list[str]) -> None:
    if len(argv) != 2:
        raise SystemExit(f"usage: {argv[0]} path/to/stars.8.json")
    arrays = convert(pathlib.Path(argv[1]))
    np.savez_compressed(OUT, **arrays)
    n = len(arrays["hip"])
    nf = int(arrays["bv_filled"].sum())
    nf65 = int((arrays["bv_filled"] & (arrays["vmag"] <= 6.5)).sum())
    print(f"wrote {OUT.name}: {n} stars, V {arrays['vmag'].min():.2f}..{arrays['vmag'].max():.2f}, "
          f"{nf} B-V filled ({nf65} with V <= 6.5), {OUT.stat().st_size / 1e6:.2f} MB")


if __name__ == "__main__":
    main(sys.argv)
