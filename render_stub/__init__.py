"""render_stub: a small Embree-backed spectral renderer of naturally lit night scenes (Jensen et al. 2001, §2)."""

__version__ = "0.1.0"
