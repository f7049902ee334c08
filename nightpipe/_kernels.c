/* nightpipe._kernels: compiled per-pixel kernels of the grade stages.
 *
 * Optional: the stages use them when this module was built (setup.py compiles it on install) and
 * fall back to their OpenCV formulations otherwise (NIGHTPIPE_NATIVE=0 forces the fallback). The
 * point is fusion: one pass over a 4K frame where the OpenCV code makes a dozen, each reading and
 * writing a full buffer. Each function works on C-contiguous float32 buffers given through the
 * buffer protocol, releases the GIL (Python threads run them on disjoint rows in parallel), and
 * keeps IEEE semantics (no -ffast-math: NaN and inf behave as in the fallbacks; FMA contraction is
 * off so that every CPU computes the same bits). The loops are written for the compiler's
 * auto-vectoriser; on x86-64 with GCC they are also compiled for AVX2 and picked at load time.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <string.h>

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define NP_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define NP_CLONES
#endif

/* ln x for x in [1e-30, +inf], float32, vectorisable (no libm call): x = m 2^e with m in
 * [√½, √2), ln m = 2 atanh t = 2 (t + t³/3 + t⁵/5 + t⁷/7 + t⁹/9), t = (m − 1)/(m + 1), |t| ≤ 0.1716;
 * the first omitted term, 2 t¹¹/11, is below 7e-10. +inf gives 128 ln 2 (finite, larger than the
 * log of any finite float). Relative error against libm's logf: a few 1e-7 (float32 rounding). */
static inline float np_ln(float x) {
    uint32_t bits;
    memcpy(&bits, &x, sizeof bits);
    int32_t e = (int32_t)((bits >> 23) & 0xffu) - 127;
    uint32_t mbits = (bits & 0x007fffffu) | 0x3f800000u;
    float m;
    memcpy(&m, &mbits, sizeof m);
    int big = m > 1.41421356f;
    m = big ? 0.5f * m : m;
    e = big ? e + 1 : e;
    float t = (m - 1.0f) / (m + 1.0f);
    float t2 = t * t;
    float p = 1.0f / 9.0f;
    p = p * t2 + 1.0f / 7.0f;
    p = p * t2 + 1.0f / 5.0f;
    p = p * t2 + 1.0f / 3.0f;
    p = p * t2 + 1.0f;
    return (float)e * 0.693147181f + 2.0f * t * p;
}

/* ---------------------------------------------------------------------------------------------
 * Blue shift (Jensen et al. 2001 §3.1); the formulas are those of nightpipe/stages/blueshift.py
 * (_blueshift_rows), pixel by pixel:
 *   u = clip(ln(max(Y, 1e-30)) a + b, 0, 1), s = u²(3 − 2u), w = strength (1 − s) with
 *   1 − s = (1 − u)²(1 + 2u) and 1 − w = (1 − strength) + strength s (no cancelling differences);
 *   W = X + Y + Z; where W ≤ 0 or NaN: (X, Y, Z, W) := (x_b, y_b, z_b, 1) for the chromaticity;
 *   Y' = (1 − w) Y + k w V;  X' = ((1 − w) X + x_b w W) · Y' / max((1 − w) Y + y_b w W, 1e-12 W).
 */
NP_CLONES
static void blueshift_px(const float *restrict src, float *restrict dst, Py_ssize_t n,
                         float strength, float xb, float yb, float a, float b, float k) {
    const float zb = 1.0f - xb - yb;
    for (Py_ssize_t i = 0; i < n; i++) {
        const float X = src[4 * i], Y = src[4 * i + 1], Z = src[4 * i + 2], V = src[4 * i + 3];
        float y = Y > 1e-30f ? Y : 1e-30f; /* NaN and Y ≤ 0 → 1e-30: fully scotopic */
        float u = np_ln(y) * a + b;
        u = u > 0.0f ? u : 0.0f;
        u = u < 1.0f ? u : 1.0f;
        float s = u * -2.0f + 3.0f; /* s = u²(3 − 2u), 1 − s = (1 − u)²(1 + 2u) */
        s = s * u;
        s = s * u;
        const float v = 1.0f - u;
        float w = u * (2.0f * strength) + strength;
        w = w * v;
        w = w * v;
        const float ow = s * strength + (1.0f - strength);
        float W = (X + Y) + Z;
        const int ok = W > 0.0f;
        const float Xs = ok ? X : xb, Ys = ok ? Y : yb, Zs = ok ? Z : zb;
        W = ok ? W : 1.0f;
        const float wW = w * W;
        const float Yn = (w * V) * k + Y * ow;
        float D = wW * yb + Ys * ow;
        const float floor_ = W * 1e-12f;
        D = D > floor_ ? D : floor_;
        const float r = Yn / D;
        dst[4 * i] = (wW * xb + Xs * ow) * r;
        dst[4 * i + 1] = Yn;
        dst[4 * i + 2] = (wW * zb + Zs * ow) * r;
        dst[4 * i + 3] = V;
    }
}

/* A float32 buffer of the caller's object, checked for size (in floats) and contiguity. */
static int get_floats(PyObject *obj, Py_buffer *view, int writable, Py_ssize_t n, const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0)
        return -1;
    if (view->itemsize != 4 || view->format == NULL || strcmp(view->format, "f") != 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a float32 buffer", name);
        PyBuffer_Release(view);
        return -1;
    }
    if (n >= 0 && view->len / 4 < n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd floats needed, buffer has %zd", name, n,
                     view->len / 4);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static PyObject *py_blueshift(PyObject *self, PyObject *args) {
    PyObject *src_o, *dst_o;
    float strength, xb, yb, a, b, k;
    if (!PyArg_ParseTuple(args, "OOffffff:blueshift", &src_o, &dst_o, &strength, &xb, &yb, &a, &b,
                          &k))
        return NULL;
    Py_buffer src, dst;
    if (get_floats(src_o, &src, 0, -1, "blueshift src") < 0)
        return NULL;
    Py_ssize_t n = src.len / 16;
    if (get_floats(dst_o, &dst, 1, 4 * n, "blueshift dst") < 0) {
        PyBuffer_Release(&src);
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    blueshift_px((const float *)src.buf, (float *)dst.buf, n, strength, xb, yb, a, b, k);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&src);
    PyBuffer_Release(&dst);
    Py_RETURN_NONE;
}

static PyObject *py_ln(PyObject *self, PyObject *args) {
    PyObject *src_o, *dst_o;
    if (!PyArg_ParseTuple(args, "OO:ln", &src_o, &dst_o))
        return NULL;
    Py_buffer src, dst;
    if (get_floats(src_o, &src, 0, -1, "ln src") < 0)
        return NULL;
    Py_ssize_t n = src.len / 4;
    if (get_floats(dst_o, &dst, 1, n, "ln dst") < 0) {
        PyBuffer_Release(&src);
        return NULL;
    }
    const float *s = (const float *)src.buf;
    float *d = (float *)dst.buf;
    for (Py_ssize_t i = 0; i < n; i++)
        d[i] = np_ln(s[i] > 1e-30f ? s[i] : 1e-30f);
    PyBuffer_Release(&src);
    PyBuffer_Release(&dst);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"blueshift", py_blueshift, METH_VARARGS,
     "blueshift(src, dst, strength, xb, yb, a, b, k): the §3.1 shift of n XYZV pixels (float32, "
     "n·4 values each; dst may be src). u = clip(ln(max(Y, 1e-30))·a + b, 0, 1)."},
    {"ln", py_ln, METH_VARARGS,
     "ln(src, dst): dst = ln(max(src, 1e-30)) by the kernels' own float32 logarithm (for tests)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernels",
    "Compiled per-pixel kernels of nightpipe's grade stages (optional; see nightpipe/_kernels.c).",
    -1, methods,
};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&module); }
