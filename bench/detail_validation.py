"""Validation and timing of the loss-of-detail stage (Jensen et al. 2001 §3.2).

Prints:

- the issue's acceptance figures, on ``grating_step_image`` (1e-3 cd/m², 20° over 512 px): the
  fraction of a 4 cpd, 20 % grating's contrast kept, and a 10:1 step's 10-90 % width before and
  after, for both methods (targets for ``edge-stopping``: ≤ 10 % kept, ≤ 1.5 px);
- fast blur vs the brute-force per-pixel reference: max relative error per pixel (|fast − ref| /
  |ref|), its 99.9th percentile, and the max error as a fraction of the image's peak, on small
  night scenes (texture only; texture with 10:1, 4:1 and 3:1 edges) with each method's σ map, at
  the default level ratio √2 and at 2^(1/4);
- 4K timing (3840×2160, best of N, wall and process CPU) of each method on the demo night test
  chart (the frame ``bench/grade_4k.py`` grades), and the peer ``oiiotool in.exr -o out.exr`` on the
  same frame as a 4K XYZV half piz EXR, measured in the same run, with the ratios.

Usage: python bench/detail_validation.py [--repeat N] [--no-peer] [--no-4k]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from nightpipe.stages import detail as D
from nightpipe.stages._common import pixels_per_degree

BIN = Path(sys.executable).parent
FOV_DEG, WIDTH_PX = 20.0, 512


def acceptance(img):
    """(grating contrast, 10-90 % edge width px) of a grating_step_image or its blurred version."""
    period = pixels_per_degree(WIDTH_PX, FOV_DEG) / D.ACUITY_GRATING_CPD
    length = int(round(int((WIDTH_PX - 128) / period) * period))
    grating = img[8:40, 64 : 64 + length, 1].astype(np.float64).mean(axis=0)
    edge = img[80:112, WIDTH_PX // 2 - 40 : WIDTH_PX // 2 + 40, 1].astype(np.float64).mean(axis=0)
    return D.grating_contrast(grating, period), D.edge_width_10_90_px(edge)


def small_scene(h, w, *, edges, seed=5):
    """Night texture at 1e-3 cd/m² (log-normal 20 %) with or without 10:1 / 4:1 / 3:1 edges."""
    rng = np.random.default_rng(seed)
    x = np.arange(w)[None, :] + 0.0
    y = np.arange(h)[:, None] + 0.0
    tex = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 1.5)
    Y = 1e-3 * np.exp(0.2 * tex / tex.std()) * np.ones((h, w))
    if edges:
        Y = np.where((x > 0.53 * w) & (y > 0.22 * h) & (y < 0.78 * h), 10.0 * Y, Y)
        Y = np.where(np.hypot(x - 0.25 * w, y - 0.72 * h) < 0.14 * min(h, w), 0.25 * Y, Y)
        Y = np.where(np.abs(y - 0.5 * x - 5) < 0.8, 3.0 * Y, Y)
    return np.stack([0.95 * Y, Y, 1.09 * Y, 2.3 * Y], axis=-1).astype(np.float32)


def timed(fn, repeat):
    wall, cpu = float("inf"), float("inf")
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def oiiotool_peer(img, repeat):
    import OpenImageIO as oiio

    work = Path(tempfile.mkdtemp(prefix="nightpipe-detail-"))
    src, dst = work / "in.exr", work / "out.exr"
    spec = oiio.ImageSpec(img.shape[1], img.shape[0], 4, "half")
    spec.channelnames = ("X", "Y", "Z", "V")
    spec.attribute("compression", "piz")
    out = oiio.ImageOutput.create(str(src))
    out.open(str(src), spec)
    out.write_image(img.astype(np.float16))
    out.close()
    cmd = [str(BIN / "oiiotool"), str(src), "-o", str(dst)]
    subprocess.run(cmd, check=True)  # warm the file cache
    t, _ = timed(lambda: subprocess.run(cmd, check=True), repeat)
    for p in work.iterdir():
        p.unlink()
    work.rmdir()
    return t


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="timing repeats (best of)")
    ap.add_argument("--no-peer", action="store_true", help="skip the oiiotool measurement")
    ap.add_argument("--no-4k", action="store_true", help="skip the 4K timings")
    args = ap.parse_args()
    report = {}

    print("Acceptance (grating_step_image: 1e-3 cd/m², 20° over 512 px, 25.34 px/degree)")
    img = D.grating_step_image(width_px=WIDTH_PX, fov_deg=FOV_DEG)
    c0, w0 = acceptance(img)
    print(f"  input: grating contrast {c0:.4f}, edge 10-90 % width {w0:.3f} px")
    for method in ("edge-stopping", "jensen2001"):
        c, w = acceptance(D.detail(img, method=method, fov_deg=FOV_DEG))
        ok = c / c0 <= 0.10 and w <= 1.5
        print(f"  {method:13s}: grating contrast kept {100 * c / c0:5.2f} %, edge width "
              f"{w0:.2f} → {w:.2f} px  (≤ 10 %, ≤ 1.5 px: {'met' if ok else 'not met'})")
        report[method] = {"grating_kept": round(c / c0, 4), "edge_width_px": round(w, 3)}

    print("\nFast blur vs brute-force reference (per-pixel |fast − ref| / |ref|)")
    cases = []
    for edges in (False, True):
        # σ0 2.8 px (25.3 px/degree) on 64², 8.5 px (76 px/degree) on 96²
        for size, fov in (((64, 64), FOV_DEG * 64 / WIDTH_PX), ((96, 96), FOV_DEG * 96 / 1536)):
            scene = small_scene(*size, edges=edges)
            for method, fn in (("jensen2001", D.detail_sigma_Jensen2001),
                               ("edge-stopping", D.detail_sigma_edgestopping)):
                sigma = fn(scene, fov_deg=fov)
                cases.append((edges, size, method, scene, sigma,
                              D.blur_variable_gaussian_reference(scene, sigma)))
    errors = {}
    for ratio, label in ((D.LEVEL_RATIO, "√2 (default)"), (2**0.25, "2^(1/4)")):
        for edges, size, method, scene, sigma, ref in cases:
            fast = D.blur_variable_gaussian(scene, sigma, level_ratio=ratio)
            rel = np.abs(fast - ref) / np.abs(ref)
            peak = np.abs(fast - ref).max() / np.abs(ref).max()
            kind = "edges" if edges else "texture"
            name = f"{kind} {size[0]}² σmax {sigma.max():4.1f} px {method}"
            print(f"  ratio {label:13s} {name:42s}: max {100 * rel.max():5.2f} %, "
                  f"p99.9 {100 * np.percentile(rel, 99.9):5.2f} %, of peak {100 * peak:5.2f} %")
            errors[f"{label}|{name}"] = round(float(rel.max()), 5)
    report["fast_vs_reference_max_rel"] = errors

    if not args.no_4k:
        from nightpipe.demo import night_test_chart

        frame, meta = night_test_chart(3840)
        fov = float(meta["fov_deg"])
        sigma = D.detail_sigma_edgestopping(frame, fov_deg=fov)
        print(f"\n4K timing: demo night test chart {frame.shape[1]}×{frame.shape[0]}, "
              f"fov {fov:g}°, "
              f"σ0 = {D.SIGMA0_DEG * pixels_per_degree(frame.shape[1], fov):.2f} px, "
              f"best of {args.repeat}, cv2 threads {cv2.getNumThreads()}")
        timings = {}
        for method in ("edge-stopping", "jensen2001"):
            D.detail(frame, method=method, fov_deg=fov)  # warm up
            wall, cpu = timed(lambda m=method: D.detail(frame, method=m, fov_deg=fov), args.repeat)
            timings[method] = wall
            print(f"  {method:13s}: {wall:.3f} s wall, {cpu:.3f} s CPU")
        wall, cpu = timed(lambda: D.blur_variable_gaussian(frame, sigma), args.repeat)
        print(f"  blur only (edge-stopping σ map given): {wall:.3f} s wall, {cpu:.3f} s CPU")
        copy_wall, _ = timed(frame.copy, args.repeat)
        print(f"  peer numpy copy of the frame: {copy_wall:.3f} s")
        report["t_4k_s"] = {k: round(v, 3) for k, v in timings.items()}
        if not args.no_peer:
            t_peer = oiiotool_peer(frame, max(1, min(args.repeat, 3)))
            print(f"  peer oiiotool in.exr -o out.exr: {t_peer:.3f} s (4K XYZV half piz)")
            for method, t in timings.items():
                print(f"  ratio {method} / oiiotool: {t / t_peer:.2f}  (stage budget ≈ 0.3-0.4 s)")
            report["t_oiiotool_s"] = round(t_peer, 3)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
