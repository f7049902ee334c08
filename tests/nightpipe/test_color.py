"""Colour-space matrices against published values; white-point convention; Larson's V estimate."""

import numpy as np
import pytest

from nightpipe import color


def test_rec709_npm_matches_itu():
    cs = color.COLORSPACES["Linear Rec.709 (sRGB)"]
    M = color.primaries_to_xyz_matrix(cs.red, cs.green, cs.blue, cs.white)
    ref = [[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]  # IEC 61966-2-1
    np.testing.assert_allclose(M, ref, atol=1.5e-4)


def test_acescg_npm_matches_academy():
    cs = color.COLORSPACES["ACEScg"]
    M = color.primaries_to_xyz_matrix(cs.red, cs.green, cs.blue, cs.white)
    ref = [[0.6624542, 0.1340042, 0.1561877], [0.2722287, 0.6740818, 0.0536895],
           [-0.0055746, 0.0040607, 1.0103391]]  # Academy TB-2014-004
    np.testing.assert_allclose(M, ref, atol=2e-6)


def test_bradford_d65_to_d50_matches_lindbloom():
    M = color.chromatic_adaptation_matrix_Bradford(color.WHITE_D65, (0.3457, 0.3585))
    ref = [[1.0478112, 0.0228866, -0.0501270], [0.0295424, 0.9904844, -0.0170491],
           [-0.0092345, 0.0150436, 0.7521316]]
    # Lindbloom builds it from tabulated XYZ whites (D50 Z = 0.82521) rather than from xy
    # (0.3457, 0.3585 gives Z = 0.82494): that difference alone is 3e-4 on the last element.
    np.testing.assert_allclose(M, ref, atol=4e-4)


@pytest.mark.parametrize("name", list(color.COLORSPACES))
def test_rgb_white_is_equal_energy_and_round_trips(name):
    M = color.rgb_to_xyz_matrix(name)
    np.testing.assert_allclose(M @ [1, 1, 1], [1, 1, 1], atol=1e-9)
    np.testing.assert_allclose(color.xyz_to_rgb_matrix(name) @ M, np.eye(3), atol=1e-9)


def test_d65_connection_maps_equal_energy_to_d65():
    np.testing.assert_allclose(color.M_XYZ_E_TO_D65 @ [1, 1, 1], [0.95046, 1.0, 1.08906], atol=2e-4)


def test_chromaticities_lookup():
    aces = [0.713, 0.293, 0.165, 0.830, 0.128, 0.044, 0.32168, 0.33767]
    assert color.colorspace_from_chromaticities(aces) == "ACEScg"
    assert color.colorspace_from_chromaticities([0.7, 0.3, 0.2, 0.7, 0.1, 0.05, 0.31, 0.33]) is None
    np.testing.assert_allclose(color.chromaticities_to_xyz_matrix(aces), color.rgb_to_xyz_matrix("ACEScg"))


def test_resolve_names_and_error_lists_valid():
    assert color.resolve_colorspace("acescg") == "ACEScg"
    assert color.resolve_colorspace("linear rec.709 (srgb)") == "Linear Rec.709 (sRGB)"
    with pytest.raises(ValueError, match="ACEScg"):
        color.resolve_colorspace("AdobeRGB")


def test_larson_v_estimate_literal():
    # V = Y [1.33 (1 + (Y + Z)/X) − 1.68]: X = 0.5, Y = 1, Z = 2 → 1.33 · 7 − 1.68 = 7.63
    assert float(color.estimate_V_Larson1997(np.array([0.5, 1.0, 2.0]))) == pytest.approx(7.63, rel=1e-6)
    out = color.estimate_V_Larson1997(np.array([[0.0, 1.0, 1.0], [1.0, -1.0, 1.0], [5.0, 1.0, 0.0]]))
    assert out[0] == 0 and out[1] == 0 and out[2] == 0  # X ≤ 0, Y ≤ 0, and clamped negative
