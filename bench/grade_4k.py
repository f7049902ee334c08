"""Benchmark: `nightpipe grade` (default night graph) on a 4K XYZV EXR vs `oiiotool in -o out`.

Makes a 3840×2160 half-float piz XYZV EXR of the night test chart, then times, best of 3 each, in
the same run: the full command `nightpipe grade in.exr -o out.exr` (process start, imports, read,
all stages, write) and `oiiotool in.exr -o out.exr` (read + write of the same file), in turns
(one of each, then again: the machine's load changes from second to second, and a peer timed
apart from the grade once made the ratio look 20 % better than it was). Prints both and their
ratio. Target: ratio ≤ 2.0.

Usage: python bench/grade_4k.py [--repeat N] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BIN = Path(sys.executable).parent


def timed(cmd):
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return time.perf_counter() - t0


def best_of_alternating(cmds, n):
    """Best of n for each command, run in turns (a, b, a, b, ...): the machine's load changes
    from second to second here, and both sides see the same conditions."""
    times = [[] for _ in cmds]
    for _ in range(n):
        for t, cmd in zip(times, cmds):
            t.append(timed(cmd))
    return [(min(t), t) for t in times]


def machine() -> str:
    """CPU model and the cores this process may use (the ratio depends on the CPU: oiiotool's piz
    read and write and the stages do not scale alike)."""
    import os
    import platform

    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            model = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")),
                         model)
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{model}, {cores} cores"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--keep", metavar="DIR", help="keep the input and outputs in DIR")
    args = ap.parse_args()

    from nightpipe import io
    from nightpipe.demo import night_test_chart

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="nightpipe-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    src = work / "night_4k.exr"
    xyzv, meta = night_test_chart(3840)
    assert xyzv.shape == (2160, 3840, 4), xyzv.shape
    io.write_xyzv_exr(src, xyzv, dtype="half", compression="piz", force=True,
                      attributes={"nightpipe:fov": float(meta["fov_deg"]), "nightpipe:units": "cd/m^2"})
    print(f"input: {src} ({src.stat().st_size / 1e6:.1f} MB, 3840×2160 XYZV half piz)")
    print(f"machine: {machine()}")

    oiio_cmd = [str(BIN / "oiiotool"), str(src), "-o", str(work / "oiiotool_out.exr")]
    grade_cmd = [str(BIN / "nightpipe"), "grade", str(src), "-o", str(work / "graded.exr"), "--quiet"]
    # Byte-compile the project once, as a first import does on a user's machine (the sandboxes this
    # runs in set PYTHONDONTWRITEBYTECODE, so every run would otherwise recompile nightpipe's
    # modules: ~40 ms). Then warm the file cache and the imports once (cold first runs are several
    # times slower).
    import compileall

    root = Path(__file__).resolve().parents[1]
    for pkg in ("nightpipe", "render_stub"):
        compileall.compile_dir(str(root / pkg), quiet=1)
    subprocess.run(oiio_cmd, check=True)
    subprocess.run(grade_cmd, check=True)
    (t_oiio, all_oiio), (t_grade, all_grade) = best_of_alternating([oiio_cmd, grade_cmd],
                                                                   args.repeat)
    stats = subprocess.run(grade_cmd[:-1] + ["--stats"], check=True, capture_output=True, text=True).stderr
    ratio = t_grade / t_oiio
    print(stats)
    print(f"oiiotool read+write  best of {args.repeat}: {t_oiio:.2f} s  (all: {', '.join(f'{t:.2f}' for t in all_oiio)})")
    print(f"nightpipe grade      best of {args.repeat}: {t_grade:.2f} s  (all: {', '.join(f'{t:.2f}' for t in all_grade)})")
    print(f"ratio grade / oiiotool: {ratio:.2f}  (target ≤ 2.0: {'met' if ratio <= 2.0 else 'NOT met'})")
    print(json.dumps({"oiiotool_s": round(t_oiio, 3), "grade_s": round(t_grade, 3), "ratio": round(ratio, 3),
                      "machine": machine()}))
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
