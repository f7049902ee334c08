"""The optional compiled kernels (``nightpipe._kernels``, built from nightpipe/_kernels.c).

A stage asks :func:`kernels` for the module and uses its OpenCV formulation when it gets None:
when the extension was not built (no C compiler at install) or ``NIGHTPIPE_NATIVE=0`` is set
(read at each call, so a test or a user can compare the two). Both give the same results within
float32 rounding; the tests run each stage both ways.
"""

from __future__ import annotations

import os

__all__ = ["ENV", "kernels", "available", "on_two_threads", "strided_floats"]

#: Environment variable: ``0`` makes every stage use its OpenCV formulation.
ENV = "NIGHTPIPE_NATIVE"

try:
    from .. import _kernels as _module
except ImportError:  # not built
    _module = None


def available() -> bool:
    """Whether the compiled kernels were built (whatever ``NIGHTPIPE_NATIVE`` says)."""
    return _module is not None


def kernels():
    """The compiled kernels module, or None: not built, or turned off by ``NIGHTPIPE_NATIVE=0``."""
    if _module is None or os.environ.get(ENV, "1").strip() == "0":
        return None
    return _module


def on_two_threads(fn, n_rows: int, min_rows: int = 64) -> None:
    """Run ``fn(start, stop)`` on the two halves of [0, n_rows), one on a helper thread (the
    kernels release the GIL). Fewer than ``min_rows`` rows run in this thread alone."""
    if n_rows < min_rows:
        fn(0, n_rows)
        return
    import concurrent.futures

    mid = n_rows // 2
    with concurrent.futures.ThreadPoolExecutor(1) as helper:
        other = helper.submit(fn, mid, n_rows)
        fn(0, mid)
        other.result()


def strided_floats(a):
    """(base, offset, n, stride) such that the float32 values of ``a``, in C order, are
    base[offset + i · stride], i < n, with ``base`` a C-contiguous float32 array (the one ``a`` is a
    view of: a channel of an image, for example); None when ``a`` is not laid out that way."""
    import numpy as np

    if not isinstance(a, np.ndarray) or a.dtype != np.float32 or a.size == 0:
        return None
    base = a
    while isinstance(base.base, np.ndarray):
        base = base.base
    if not (base.dtype == np.float32 and base.flags["C_CONTIGUOUS"]):
        return None
    step = a.strides[-1] if a.ndim else 4
    if step <= 0 or step % 4:
        return None
    for k in range(a.ndim - 1):  # every axis continues the last one's stride
        if a.strides[k] != a.shape[k + 1] * a.strides[k + 1]:
            return None
    start = a.__array_interface__["data"][0] - base.__array_interface__["data"][0]
    if start < 0 or start % 4:
        return None
    offset, stride = start // 4, step // 4
    if offset + (a.size - 1) * stride >= base.size:
        return None
    return base, offset, a.size, stride
