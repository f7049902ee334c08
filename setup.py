"""Build of nightpipe's optional compiled kernels (everything else is in pyproject.toml).

``nightpipe._kernels`` (nightpipe/_kernels.c) fuses the per-pixel passes of the grade stages. It
is optional: where no C compiler is found the install goes on without it and the stages use their
OpenCV formulations (same results within float32 rounding; ``nightpipe doctor`` says which).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "nightpipe._kernels",
            sources=["nightpipe/_kernels.c"],
            # IEEE semantics kept (no -ffast-math; -fno-trapping-math only says that nothing reads
            # the floating-point exception flags, which lets the loops vectorise); no FMA
            # contraction, so that the AVX2 and the baseline builds compute the same bits.
            extra_compile_args=["-O3", "-ffp-contract=off", "-fno-trapping-math", "-std=c11"],
            optional=True,
        )
    ]
)
