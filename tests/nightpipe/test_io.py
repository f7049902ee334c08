"""Tests for nightpipe.io: reading XYZV/RGB images through OIIO, EXR and display writes.

Every input is a tiny synthetic file written in ``tmp_path`` with OIIO directly (not with the
module under test), so the reader is checked against files it did not produce.
"""

from __future__ import annotations

import json
import os

import numpy as np
import OpenImageIO as oiio
import pytest

from nightpipe import color
from nightpipe import io as nio

ACESCG_CHROMS = (0.713, 0.293, 0.165, 0.830, 0.128, 0.044, 0.32168, 0.33767)
REC709_CHROMS = (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290)


def make_exr(path, channels, *, fmt="float", attrs=None, tile=None, data_window=None,
             display_window=None, compression="zip"):
    """Write an EXR with OIIO: ``channels`` maps name → (H, W) array (in the given order)."""
    names = list(channels)
    arrays = [np.asarray(channels[n], dtype=np.float32) for n in names]
    h, w = arrays[0].shape
    spec = oiio.ImageSpec(w, h, len(names), fmt)
    spec.channelnames = tuple(names)
    spec.attribute("compression", compression)
    if tile:
        spec.tile_width, spec.tile_height = tile
    if data_window:
        spec.x, spec.y = data_window
    if display_window:
        spec.full_x, spec.full_y, spec.full_width, spec.full_height = display_window
    for name, value in (attrs or {}).items():
        if isinstance(value, tuple):
            spec.attribute(name, oiio.TypeDesc(f"float[{len(value)}]"), value)
        else:
            spec.attribute(name, value)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec), out.geterror()
    assert out.write_image(np.stack(arrays, axis=-1)), out.geterror()
    out.close()
    return str(path)


def read_raw(path):
    """Channel name → float32 (H, W) of the first part, plus the spec."""
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    spec = oiio.ImageSpec(inp.spec())
    pixels = inp.read_image(0, 0, 0, spec.nchannels, "float")
    inp.close()
    pixels = np.asarray(pixels).reshape(spec.height, spec.width, spec.nchannels)
    return {n: pixels[:, :, i] for i, n in enumerate(spec.channelnames)}, spec


def ramp(h=3, w=5, offset=0.0):
    return (np.arange(h * w, dtype=np.float32).reshape(h, w) + 1.0 + offset) * 0.25


ABS = {"nightpipe:units": "cd/m^2"}


# --------------------------------------------------------------------------------------------
# Reading XYZV


def test_xyzv_channels_found_by_name_in_any_order(tmp_path):
    X, Y, Z, V = ramp(), ramp(offset=100), ramp(offset=200), ramp(offset=300)
    p = make_exr(tmp_path / "s.exr", {"V": V, "Z": Z, "X": X, "Y": Y}, attrs=ABS)
    img = nio.read_image(p)
    assert img.xyzv.dtype == np.float32 and img.xyzv.shape == (3, 5, 4)
    assert img.xyzv.flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(img.xyzv[..., 0], X)
    np.testing.assert_array_equal(img.xyzv[..., 1], Y)
    np.testing.assert_array_equal(img.xyzv[..., 2], Z)
    np.testing.assert_array_equal(img.xyzv[..., 3], V)
    assert img.source_colorspace is None and img.is_xyz
    assert not img.v_estimated and img.warnings == []
    assert img.alpha is None and img.extra == {}
    assert img.path == p and img.nits == 1.0


def test_layer_prefix_is_found_and_other_channels_are_extra(tmp_path):
    T = ramp(offset=7)
    chans = {f"beauty.{c}": ramp(offset=i) for i, c in enumerate("XYZV")}
    chans["T"] = T
    p = make_exr(tmp_path / "l.exr", chans, attrs=ABS)
    img = nio.read_image(p)
    assert img.layer == "beauty"
    np.testing.assert_array_equal(img.xyzv[..., 1], ramp(offset=1))
    assert set(img.extra) == {"T"}
    np.testing.assert_array_equal(img.extra["T"], T)
    assert nio.read_image(p, layer="beauty").layer == "beauty"
    with pytest.raises(nio.ImageIOError, match="layer 'nope'.*'beauty'"):
        nio.read_image(p, layer="nope")


def test_two_layers_are_ambiguous_and_the_error_lists_them(tmp_path):
    chans = {f"{layer}.{c}": ramp(offset=i) for layer in ("left", "right") for i, c in enumerate("XYZV")}
    p = make_exr(tmp_path / "two.exr", chans, attrs=ABS)
    with pytest.raises(nio.ImageIOError) as err:
        nio.read_image(p)
    msg = str(err.value)
    assert p in msg and "'left'" in msg and "'right'" in msg
    img = nio.read_image(p, layer="right")
    assert img.layer == "right"
    assert set(img.extra) == {f"left.{c}" for c in "XYZV"}


def test_xyz_without_v_gets_v_estimated_with_a_warning(tmp_path):
    one = np.ones((2, 2), np.float32)
    p = make_exr(tmp_path / "xyz.exr", {"X": one, "Y": one, "Z": one}, attrs=ABS)
    img = nio.read_image(p)
    assert img.v_estimated
    # Larson et al. 1997 for a flat white at 1 cd/m²: 1.33 · 3 − 1.68 = 2.31.
    np.testing.assert_allclose(img.xyzv[..., 3], 2.31, rtol=1e-6)
    assert any("V" in w and "Larson" in w for w in img.warnings)


# --------------------------------------------------------------------------------------------
# Reading RGB


def test_rgb_with_acescg_chromaticities_gives_acescg_xyz(tmp_path):
    R = np.array([[1.0, 0.0, 0.0, 1.0]], np.float32)
    G = np.array([[0.0, 1.0, 0.0, 1.0]], np.float32)
    B = np.array([[0.0, 0.0, 1.0, 1.0]], np.float32)
    attrs = {"chromaticities": ACESCG_CHROMS, **ABS}
    p = make_exr(tmp_path / "ap1.exr", {"R": R, "G": G, "B": B}, attrs=attrs)
    img = nio.read_image(p)
    assert img.source_colorspace == "ACEScg"
    # AP1 green's luminance: 0.674 in AP1's normalised primary matrix (Academy S-2014-004); the
    # Bradford adaptation to equal-energy white moves it by ~0.013. Rec.709 would give ~0.71.
    assert abs(img.xyzv[0, 1, 1] - 0.674) < 0.02
    # White (1, 1, 1) is equal-energy white with Y = 1 (the contract's white convention).
    np.testing.assert_allclose(img.xyzv[0, 3, :3], [1.0, 1.0, 1.0], atol=1e-5)
    rgb = np.stack([R, G, B], axis=-1)[0]
    expected = rgb @ color.rgb_to_xyz_matrix("ACEScg").T
    np.testing.assert_allclose(img.xyzv[0, :, :3], expected, atol=1e-6)
    assert img.v_estimated
    np.testing.assert_allclose(img.xyzv[..., 3], color.estimate_V_Larson1997(img.xyzv[..., :3]))


def test_rgb_without_chromaticities_is_rec709_with_warnings(tmp_path):
    R = np.array([[1.0]], np.float32)
    zero = np.zeros((1, 1), np.float32)
    p = make_exr(tmp_path / "plain.exr", {"R": R, "G": zero, "B": zero})
    img = nio.read_image(p)
    assert img.source_colorspace == "Linear Rec.709 (sRGB)"
    np.testing.assert_allclose(
        img.xyzv[0, 0, :3], color.rgb_to_xyz_matrix("lin_rec709")[:, 0], rtol=1e-6
    )
    joined = " ".join(img.warnings)
    assert "Rec.709" in joined and "absolute scale" in joined and "estimated" in joined


def test_colorspace_argument_overrides_the_default(tmp_path):
    G = np.ones((1, 1), np.float32)
    zero = np.zeros((1, 1), np.float32)
    p = make_exr(tmp_path / "g.exr", {"R": zero, "G": G, "B": zero}, attrs=ABS)
    img = nio.read_image(p, colorspace="acescg")
    assert img.source_colorspace == "ACEScg"
    np.testing.assert_allclose(img.xyzv[0, 0, 1], color.rgb_to_xyz_matrix("ACEScg")[1, 1], rtol=1e-6)
    with pytest.raises(ValueError, match="valid names"):
        nio.read_image(p, colorspace="not-a-space")


def test_nits_scales_xyz_and_v(tmp_path):
    chans = {"R": ramp(), "G": ramp(offset=1), "B": ramp(offset=2)}
    p = make_exr(tmp_path / "n.exr", chans)
    base = nio.read_image(p)
    scaled = nio.read_image(p, nits=250.0)
    np.testing.assert_allclose(scaled.xyzv, base.xyzv * 250.0, rtol=1e-5)
    assert scaled.nits == 250.0
    assert not any("absolute scale" in w for w in scaled.warnings)
    assert any("absolute scale" in w for w in base.warnings)
    with pytest.raises(ValueError, match="nits"):
        nio.read_image(p, nits=-1.0)


def test_alpha_is_carried_and_not_extra(tmp_path):
    A = np.full((3, 5), 0.5, np.float32)
    p = make_exr(tmp_path / "rgba.exr", {"R": ramp(), "G": ramp(), "B": ramp(), "A": A}, attrs=ABS)
    img = nio.read_image(p)
    np.testing.assert_array_equal(img.alpha, A)
    assert img.extra == {}
    out = tmp_path / "rgba_out.exr"
    nio.write_exr(out, img)
    chans, _ = read_raw(out)
    assert set(chans) == {"R", "G", "B", "A"}
    np.testing.assert_array_equal(chans["A"], A)


def test_png_is_decoded_from_srgb(tmp_path):
    p = str(tmp_path / "in.png")
    spec = oiio.ImageSpec(2, 1, 3, "uint8")
    out = oiio.ImageOutput.create(p)
    out.open(p, spec)
    out.write_image(np.array([[[255, 255, 255], [128, 128, 128]]], np.uint8))
    out.close()
    img = nio.read_image(p)
    # sRGB EOTF (IEC 61966-2-1): code 128 → ((128/255 + 0.055) / 1.055)^2.4 = 0.2158605.
    np.testing.assert_allclose(img.xyzv[0, 0, 1], 1.0, rtol=1e-5)
    np.testing.assert_allclose(img.xyzv[0, 1, 1], 0.2158605, rtol=1e-4)
    assert any("sRGB" in w for w in img.warnings)


# --------------------------------------------------------------------------------------------
# File structure: tiles, mip-maps, parts, windows, dtype


def test_tiled_file(tmp_path):
    X = np.random.default_rng(1).random((20, 24), dtype=np.float32)
    chans = {"X": X, "Y": X + 1, "Z": X + 2, "V": X + 3}
    p = make_exr(tmp_path / "t.exr", chans, tile=(16, 16), attrs=ABS)
    img = nio.read_image(p)
    np.testing.assert_array_equal(img.xyzv[..., 0], X)
    np.testing.assert_array_equal(img.xyzv[..., 3], X + 3)


def test_mipmapped_file_reads_the_top_level(tmp_path):
    rng = np.random.default_rng(2)
    a = rng.random((16, 16, 4), dtype=np.float32)
    buf = oiio.ImageBuf(oiio.ImageSpec(16, 16, 4, "float"))
    buf.set_pixels(oiio.ROI(), a)
    buf.specmod().channelnames = ("X", "Y", "Z", "V")
    config = oiio.ImageSpec()
    config.attribute("compression", "zip")
    p = str(tmp_path / "mip.exr")
    assert oiio.ImageBufAlgo.make_texture(oiio.MakeTxTexture, buf, p, config), oiio.geterror()
    inp = oiio.ImageInput.open(p)
    assert inp.seek_subimage(0, 1)  # the file really is mip-mapped
    inp.close()
    img = nio.read_image(p)
    assert img.xyzv.shape == (16, 16, 4)
    np.testing.assert_array_equal(img.xyzv, a)


def _write_multipart(path):
    s0 = oiio.ImageSpec(4, 2, 1, "float")
    s0.channelnames = ("depth.Z",)
    s0.attribute("oiio:subimagename", "depth")
    s1 = oiio.ImageSpec(4, 2, 4, "half")
    s1.channelnames = ("X", "Y", "Z", "V")
    s1.attribute("oiio:subimagename", "main")
    s1.attribute("nightpipe:units", "cd/m^2")
    s2 = oiio.ImageSpec(4, 2, 3, "half")
    s2.channelnames = ("R", "G", "B")
    s2.attribute("oiio:subimagename", "preview")
    out = oiio.ImageOutput.create(path)
    assert out.open(path, (s0, s1, s2))
    out.write_image(np.full((2, 4, 1), 9.0, np.float32))
    assert out.open(path, s1, "AppendSubimage")
    out.write_image(np.tile(np.array([1, 2, 3, 4], np.float32), (2, 4, 1)))
    assert out.open(path, s2, "AppendSubimage")
    out.write_image(np.full((2, 4, 3), 0.5, np.float32))
    out.close()
    return path


def test_multipart_default_index_and_name(tmp_path):
    p = _write_multipart(str(tmp_path / "mp.exr"))
    img = nio.read_image(p)  # part 0 has no usable set: the first usable part is "main"
    assert img.part == 1 and img.part_name == "main"
    np.testing.assert_array_equal(img.xyzv[0, 0], [1, 2, 3, 4])
    assert img.dtype == "half"
    by_name = nio.read_image(p, part="preview")
    assert by_name.part == 2 and by_name.source_colorspace is not None
    assert nio.read_image(p, part=2).part_name == "preview"
    with pytest.raises(nio.ImageIOError, match="no part named 'beauty'.*'main'"):
        nio.read_image(p, part="beauty")
    with pytest.raises(nio.ImageIOError, match="no part 7"):
        nio.read_image(p, part=7)


def test_half_and_float_dtype_round_trip(tmp_path):
    X = ramp() * 1.001
    for fmt in ("half", "float"):
        p = make_exr(tmp_path / f"{fmt}.exr", {"X": X, "Y": X, "Z": X, "V": X}, fmt=fmt, attrs=ABS)
        img = nio.read_image(p)
        assert img.dtype == fmt
        out = tmp_path / f"{fmt}_out.exr"
        nio.write_exr(out, img)
        chans, spec = read_raw(out)
        assert str(spec.format) == fmt
        np.testing.assert_array_equal(chans["X"], img.xyzv[..., 0])
    # An explicit dtype wins over the input's.
    nio.write_exr(tmp_path / "forced.exr", img, dtype="half")
    assert str(read_raw(tmp_path / "forced.exr")[1].format) == "half"


def test_data_window_differs_from_display_window_and_is_kept(tmp_path):
    X = ramp(3, 5)
    p = make_exr(tmp_path / "dw.exr", {"X": X, "Y": X, "Z": X, "V": X}, attrs=ABS,
                 data_window=(7, 11), display_window=(0, 0, 32, 24))
    img = nio.read_image(p)
    assert img.data_window == (7, 11, 5, 3)
    assert img.display_window == (0, 0, 32, 24)
    assert img.xyzv.shape == (3, 5, 4)
    out = tmp_path / "dw_out.exr"
    nio.write_exr(out, img.with_xyzv(img.xyzv * 2))
    chans, spec = read_raw(out)
    assert (spec.x, spec.y, spec.width, spec.height) == (7, 11, 5, 3)
    assert (spec.full_x, spec.full_y, spec.full_width, spec.full_height) == (0, 0, 32, 24)
    np.testing.assert_array_equal(chans["Y"], X * 2)


# --------------------------------------------------------------------------------------------
# Writing EXR


def test_metadata_history_units_and_fov_are_written(tmp_path):
    X = ramp()
    attrs = {"nightpipe:fov": 40.0, "nightpipe:latitude": 45.5, "Copyright": "test", **ABS}
    p = make_exr(tmp_path / "meta.exr", {"X": X, "Y": X, "Z": X, "V": X}, attrs=attrs)
    img = nio.read_image(p)
    assert img.fov_deg == 40.0
    assert img.attributes["Copyright"] == "test"
    assert "compression" not in img.attributes and "oiio:subimages" not in img.attributes
    history = json.dumps({"graph": "night", "nodes": ["read", "blueshift", "write"]})
    out = tmp_path / "meta_out.exr"
    nio.write_exr(out, img, history=history, compression="zip", attributes={"nightpipe:spp": 16})
    _, spec = read_raw(out)
    assert spec.get_string_attribute("nightpipe:history") == history
    assert json.loads(spec.get_string_attribute("nightpipe:history")) == json.loads(history)
    assert spec.get_string_attribute("nightpipe:units") == "cd/m^2"
    assert spec.get_float_attribute("nightpipe:fov") == 40.0
    assert spec.get_float_attribute("nightpipe:latitude") == 45.5
    assert spec.get_int_attribute("nightpipe:spp") == 16
    assert spec.get_string_attribute("Copyright") == "test"
    assert spec.get_string_attribute("compression") == "zip"


def test_xyzv_layer_and_extra_channels_are_written_back(tmp_path):
    chans = {f"beauty.{c}": ramp(offset=i) for i, c in enumerate("XYZV")}
    chans.update({"beauty.A": np.ones((3, 5), np.float32), "T": ramp(offset=9)})
    p = make_exr(tmp_path / "l.exr", chans, attrs=ABS)
    img = nio.read_image(p)
    out = tmp_path / "l_out.exr"
    nio.write_exr(out, img.xyzv, like=img)
    got, _ = read_raw(out)
    assert set(got) == set(chans)
    for name, value in chans.items():
        np.testing.assert_array_equal(got[name], value)


def test_rgb_input_is_written_back_in_its_colour_space(tmp_path):
    rng = np.random.default_rng(3)
    rgb = rng.random((4, 6, 3), dtype=np.float32) * 4
    rgb = rgb.astype(np.float16).astype(np.float32)  # exactly representable in half
    chans = {"R": rgb[..., 0], "G": rgb[..., 1], "B": rgb[..., 2]}
    p = make_exr(tmp_path / "ap1.exr", chans, fmt="half", attrs={"chromaticities": ACESCG_CHROMS})
    img = nio.read_image(p, nits=80.0)
    assert img.source_colorspace == "ACEScg" and img.dtype == "half"
    out = tmp_path / "ap1_out.exr"
    nio.write_exr(out, img)
    got, spec = read_raw(out)
    assert set(got) == {"R", "G", "B"}
    assert str(spec.format) == "half"
    for c, name in enumerate("RGB"):
        # Half precision: 11 significant bits, relative step 2^-11 ≈ 4.9e-4.
        np.testing.assert_allclose(got[name], rgb[..., c], rtol=2**-11, atol=1e-6)
    np.testing.assert_allclose(spec.getattribute("chromaticities"), ACESCG_CHROMS, atol=1e-6)
    assert spec.get_float_attribute("nightpipe:nits") == 80.0
    again = nio.read_image(out)  # the header carries the scale and the colour space
    assert again.source_colorspace == "ACEScg" and again.nits == 80.0
    np.testing.assert_allclose(again.xyzv[..., :3], img.xyzv[..., :3], rtol=2e-3, atol=1e-5)


def test_out_colorspace_converts_and_xyz_writes_xyzv(tmp_path):
    X = ramp()
    p = make_exr(tmp_path / "x.exr", {"X": X, "Y": X * 1.1, "Z": X * 0.9, "V": X}, attrs=ABS)
    img = nio.read_image(p)
    out = tmp_path / "as_ap1.exr"
    nio.write_exr(out, img, out_colorspace="ACEScg", dtype="float")
    got, spec = read_raw(out)
    assert set(got) == {"R", "G", "B"}
    assert spec.get_string_attribute("nightpipe:colorspace") == "ACEScg"
    back = nio.read_image(out)
    assert back.source_colorspace == "ACEScg"
    np.testing.assert_allclose(back.xyzv[..., :3], img.xyzv[..., :3], rtol=1e-5, atol=1e-6)
    # An RGB input with out_colorspace XYZ gives X, Y, Z, V (absolute).
    out2 = tmp_path / "back_xyz.exr"
    nio.write_exr(out2, back, out_colorspace="CIE XYZ (absolute)")
    got2, spec2 = read_raw(out2)
    assert set(got2) == {"X", "Y", "Z", "V"}
    assert spec2.get_string_attribute("nightpipe:units") == "cd/m^2"
    assert spec2.getattribute("chromaticities") is None


def test_write_does_not_mutate_the_callers_array(tmp_path):
    xyzv = np.random.default_rng(4).random((3, 4, 4), dtype=np.float32)
    before = xyzv.copy()
    nio.write_exr(tmp_path / "a.exr", xyzv, out_colorspace="lin_rec709")
    nio.write_exr(tmp_path / "b.exr", xyzv)
    np.testing.assert_array_equal(xyzv, before)
    got, _ = read_raw(tmp_path / "b.exr")
    np.testing.assert_array_equal(got["V"], xyzv[..., 3])


def test_half_overflow_is_counted(tmp_path):
    xyzv = np.ones((2, 2, 4), np.float32)
    xyzv[0, 0, 1] = 1e6
    warnings = nio.write_exr(tmp_path / "o.exr", xyzv, dtype="half")
    assert any("1 values exceed" in w for w in warnings)
    assert nio.write_exr(tmp_path / "o2.exr", xyzv, dtype="float") == []


def test_bad_write_arguments(tmp_path):
    xyzv = np.ones((2, 2, 4), np.float32)
    with pytest.raises(ValueError, match="compression"):
        nio.write_exr(tmp_path / "c.exr", xyzv, compression="lzma")
    with pytest.raises(ValueError, match="dtype"):
        nio.write_exr(tmp_path / "c.exr", xyzv, dtype="double")
    with pytest.raises(ValueError, match=r"\(H, W, 4\)"):
        nio.write_exr(tmp_path / "c.exr", xyzv[..., :3])
    assert not os.listdir(tmp_path)


# --------------------------------------------------------------------------------------------
# Atomic writes and input protection


def test_failed_write_leaves_no_temp_file_and_no_output(tmp_path, monkeypatch):
    target = tmp_path / "out.exr"

    def boom(path, tmp, spec, pixels):
        with open(tmp, "wb") as f:
            f.write(b"partial")
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(nio, "_oiio_write", boom)
    with pytest.raises(RuntimeError, match="simulated"):
        nio.write_exr(target, np.ones((2, 2, 4), np.float32))
    assert os.listdir(tmp_path) == []
    # An existing output survives a failed overwrite unchanged.
    target.write_bytes(b"previous")
    with pytest.raises(RuntimeError):
        nio.write_display(tmp_path / "out.png", np.zeros((2, 2, 3)))
    with pytest.raises(RuntimeError):
        nio.write_exr(target, np.ones((2, 2, 4), np.float32))
    assert target.read_bytes() == b"previous"
    assert os.listdir(tmp_path) == ["out.exr"]


def test_unwritable_target_raises_and_leaves_nothing(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(nio.ImageIOError, match="file"):
        nio.write_exr(blocker / "sub" / "out.exr", np.ones((2, 2, 4), np.float32))
    assert sorted(os.listdir(tmp_path)) == ["file"]


def test_successful_write_is_clean_and_creates_folders(tmp_path):
    target = tmp_path / "new" / "dir" / "out.exr"
    nio.write_exr(target, np.ones((2, 2, 4), np.float32))
    assert os.listdir(target.parent) == ["out.exr"]
    assert os.stat(target).st_mode & 0o600 == 0o600


def test_input_is_not_overwritten_without_force(tmp_path):
    X = ramp()
    p = make_exr(tmp_path / "in.exr", {"X": X, "Y": X, "Z": X, "V": X}, attrs=ABS)
    before = open(p, "rb").read()
    img = nio.read_image(p)
    with pytest.raises(nio.ImageIOError, match="overwrite the input"):
        nio.write_exr(p, img.with_xyzv(img.xyzv * 3))
    with pytest.raises(nio.ImageIOError, match="overwrite the input"):
        nio.write_exr(tmp_path / "." / "in.exr", img.xyzv, like=img)  # same file, other spelling
    assert open(p, "rb").read() == before
    nio.write_exr(p, img.with_xyzv(img.xyzv * 3), force=True)
    np.testing.assert_array_equal(read_raw(p)[0]["X"], X * 3)


# --------------------------------------------------------------------------------------------
# Errors on read


def test_missing_and_unreadable_files_name_the_path(tmp_path):
    missing = str(tmp_path / "nope.exr")
    with pytest.raises(nio.ImageIOError, match="nope.exr.*no such file"):
        nio.read_image(missing)
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"this is not an image" * 4)
    with pytest.raises(nio.ImageIOError) as err:
        nio.read_image(bad)
    assert str(bad) in str(err.value)
    assert issubclass(nio.ImageIOError, ValueError)


def test_file_without_usable_channels(tmp_path):
    p = make_exr(tmp_path / "depth.exr", {"depth.Z": ramp(), "N.x": ramp()})
    with pytest.raises(nio.ImageIOError, match="no XYZ\\(V\\) or RGB\\(A\\) channel set.*depth.Z"):
        nio.read_image(p)


# --------------------------------------------------------------------------------------------
# Display images and format helpers


def test_png_8bit_rounds_clips_and_reports(tmp_path):
    codes = np.array([100.4, 100.6, 0.0, 255.0], np.float32) / 255.0
    rgb = np.zeros((1, 6, 3), np.float32)
    rgb[0, :4, :] = codes[:, None]
    rgb[0, 4, :] = -0.5
    rgb[0, 5, :] = 7.0
    out = tmp_path / "d.png"
    warnings = nio.write_display(out, rgb)
    assert any("6 of 18 values" in w for w in warnings)
    inp = oiio.ImageInput.open(str(out))
    assert inp.spec().format == oiio.TypeDesc("uint8")
    got = inp.read_image(0, 0, 0, 3, "uint8")
    inp.close()
    np.testing.assert_array_equal(got[0, :, 0], [100, 101, 0, 255, 0, 255])


def test_tiff_16bit_default_and_png_16bit(tmp_path):
    rgb = np.full((2, 2, 3), 0.5, np.float32)
    for name, fmt in (("d.tif", "uint16"), ("d.tiff", "uint16"), ("d8.png", "uint8")):
        nio.write_display(tmp_path / name, rgb)
        inp = oiio.ImageInput.open(str(tmp_path / name))
        assert str(inp.spec().format) == fmt, name
        inp.close()
    nio.write_display(tmp_path / "d16.png", rgb, bits=16)
    inp = oiio.ImageInput.open(str(tmp_path / "d16.png"))
    assert str(inp.spec().format) == "uint16"
    assert inp.read_image(0, 0, 0, 3, "uint16")[0, 0, 0] == 32768  # rint(0.5 · 65535)
    inp.close()


def test_jpeg_is_8bit_only(tmp_path):
    rgb = np.full((8, 8, 3), 0.25, np.float32)
    nio.write_display(tmp_path / "d.jpg", rgb)
    inp = oiio.ImageInput.open(str(tmp_path / "d.jpg"))
    assert str(inp.spec().format) == "uint8"
    assert abs(int(inp.read_image(0, 0, 0, 3, "uint8")[4, 4, 1]) - 64) <= 1
    inp.close()
    with pytest.raises(nio.ImageIOError, match="16-bit"):
        nio.write_display(tmp_path / "e.jpg", rgb, bits=16)


def test_display_rejects_unknown_format_and_nan(tmp_path):
    with pytest.raises(nio.ImageIOError, match=r"\.bmp.*\.png"):
        nio.write_display(tmp_path / "x.bmp", np.zeros((2, 2, 3)))
    bad = np.zeros((2, 2, 3))
    bad[0, 0, 0] = np.nan
    with pytest.raises(nio.ImageIOError, match="1 NaN"):
        nio.write_display(tmp_path / "x.png", bad)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        nio.write_display(tmp_path / "x.png", np.zeros((2, 2, 4)))
    assert os.listdir(tmp_path) == []


def test_display_write_protects_the_input(tmp_path):
    rgb = np.zeros((1, 1, 3), np.float32)
    p = tmp_path / "in.png"
    nio.write_display(p, rgb)
    img = nio.read_image(p)
    with pytest.raises(nio.ImageIOError, match="overwrite the input"):
        nio.write_display(p, rgb + 1, like=img)
    nio.write_display(p, rgb + 1, like=img, force=True)


def test_output_kind_and_is_display_format():
    assert nio.output_kind("a/b.EXR") == "exr"
    assert nio.output_kind("x.png") == "display" and nio.output_kind("x.jpeg") == "display"
    assert nio.is_display_format("x.tif") and not nio.is_display_format("x.exr")
    assert not nio.is_display_format("x.bmp")
    with pytest.raises(nio.ImageIOError, match=r"x\.bmp.*\.exr.*\.png"):
        nio.output_kind("x.bmp")
    with pytest.raises(nio.ImageIOError, match="no extension"):
        nio.output_kind("noext")


def test_custom_chromaticities_are_used_and_written_back(tmp_path):
    chroms = (0.70, 0.30, 0.20, 0.75, 0.14, 0.05, 0.3127, 0.3290)  # no known space
    rgb = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.25, 0.5, 2.0]]], np.float32)
    p = make_exr(tmp_path / "c.exr", {"R": rgb[..., 0], "G": rgb[..., 1], "B": rgb[..., 2]},
                 attrs={"chromaticities": chroms, **ABS})
    img = nio.read_image(p)
    assert img.source_colorspace == nio.CUSTOM_CHROMATICITIES
    assert any("match no known colour space" in w for w in img.warnings)
    expected = rgb[0] @ color.chromaticities_to_xyz_matrix(chroms).T
    np.testing.assert_allclose(img.xyzv[0, :, :3], expected, rtol=1e-5, atol=1e-7)
    out = tmp_path / "c_out.exr"
    nio.write_exr(out, img)
    got, spec = read_raw(out)
    np.testing.assert_allclose(np.stack([got[c] for c in "RGB"], -1), rgb, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(spec.getattribute("chromaticities"), chroms, atol=1e-6)


def test_colorspace_is_ignored_with_a_warning_for_xyz_channels(tmp_path):
    X = ramp()
    p = make_exr(tmp_path / "x.exr", {"X": X, "Y": X, "Z": X, "V": X}, attrs=ABS)
    img = nio.read_image(p, colorspace="ACEScg")
    assert img.source_colorspace is None
    np.testing.assert_array_equal(img.xyzv[..., 0], X)
    assert any("ignored" in w for w in img.warnings)


def test_empty_layer_name_selects_unprefixed_channels(tmp_path):
    chans = {"R": ramp(), "G": ramp(), "B": ramp(), "diffuse.R": ramp(offset=5),
             "diffuse.G": ramp(offset=5), "diffuse.B": ramp(offset=5)}
    p = make_exr(tmp_path / "aov.exr", chans, attrs=ABS)
    with pytest.raises(nio.ImageIOError, match=r"\(no prefix\).*'diffuse'"):
        nio.read_image(p)
    img = nio.read_image(p, layer="")
    assert img.layer == "" and set(img.extra) == {"diffuse.R", "diffuse.G", "diffuse.B"}


def test_write_xyzv_exr_and_output_nits(tmp_path):
    xyzv = np.random.default_rng(5).random((3, 4, 4), dtype=np.float32)
    out = tmp_path / "chart.exr"
    nio.write_xyzv_exr(out, xyzv, attributes={"nightpipe:fov": 30.0})
    img = nio.read_image(out)
    np.testing.assert_array_equal(img.xyzv, xyzv)
    assert img.warnings == [] and img.fov_deg == 30.0 and img.dtype == "float"
    assert img.channel_names == ("X", "Y", "Z", "V")
    # RGB output with nits=20: values are the absolute ones / 20, and the header records it.
    nio.write_exr(tmp_path / "rel.exr", img, out_colorspace="lin_rec709", nits=20.0)
    got, spec = read_raw(tmp_path / "rel.exr")
    rgb_abs = xyzv[..., :3] @ color.xyz_to_rgb_matrix("lin_rec709").T
    np.testing.assert_allclose(got["G"], rgb_abs[..., 1] / 20.0, rtol=1e-5, atol=1e-6)
    assert spec.get_float_attribute("nightpipe:nits") == 20.0
    np.testing.assert_allclose(nio.read_image(tmp_path / "rel.exr").xyzv[..., :3], xyzv[..., :3],
                               rtol=1e-4, atol=1e-6)


def test_typed_header_attributes_keep_their_types(tmp_path):
    p = str(tmp_path / "typed.exr")
    spec = oiio.ImageSpec(2, 2, 4, "half")
    spec.channelnames = ("X", "Y", "Z", "V")
    m = tuple(float(i) for i in range(16))
    spec.attribute("worldToCamera", oiio.TypeMatrix44, m)
    spec.attribute("smpte:TimeCode", oiio.TypeTimeCode, (0x01020304, 0))
    spec.attribute("nightpipe:ints", oiio.TypeDesc("int[3]"), (1, 2, 3))  # EXR stores a v3i
    out = oiio.ImageOutput.create(p)
    out.open(p, spec)
    out.write_image(np.ones((2, 2, 4), np.float32))
    out.close()
    img = nio.read_image(p)
    assert nio.write_exr(tmp_path / "typed_out.exr", img) == []
    _, got = read_raw(tmp_path / "typed_out.exr")
    types = {a.name: str(a.type) for a in got.extra_attribs}
    assert types["worldToCamera"] == "matrix" and types["smpte:TimeCode"] == "timecode"
    assert tuple(got.getattribute("worldToCamera")) == m
    assert tuple(got.getattribute("nightpipe:ints")) == (1, 2, 3)


def test_write_exr_rejects_other_extensions(tmp_path):
    xyzv = np.ones((2, 2, 4), np.float32)
    with pytest.raises(nio.ImageIOError, match=r"x\.webpx.*\.exr.*\.png"):
        nio.write_exr(tmp_path / "x.webpx", xyzv)
    with pytest.raises(nio.ImageIOError, match="write_display"):
        nio.write_exr(tmp_path / "x.png", xyzv)
    assert os.listdir(tmp_path) == []


def _specials(shape, seed):
    rng = np.random.default_rng(seed)
    x = (rng.standard_normal(shape) * 10.0 ** rng.uniform(-9, 6, shape)).astype(np.float32)
    x.reshape(-1)[:9] = [np.inf, -np.inf, np.nan, 1e6, 65519.0, 65520.0, 6e-8, -0.0, 2.0**-25]
    return x


@pytest.mark.parametrize("shape", [(33, 47, 4), (1, 1, 1), (1, 1, 4), (2, 1, 3), (1, 5, 1)])
def test_half_casts_are_bit_for_bit_numpys(shape):
    x = _specials((33, 47, 4), 1).reshape(-1)[: int(np.prod(shape))].reshape(shape)
    h = nio._cast_pixels(x, np.float16)
    with np.errstate(over="ignore"):
        np.testing.assert_array_equal(h.view(np.uint16), x.astype(np.float16).view(np.uint16))
    back = nio._cast_pixels(h, np.float32)
    np.testing.assert_array_equal(back.view(np.uint32), h.astype(np.float32).view(np.uint32))


def test_half_write_and_read_match_oiios_own_conversions(tmp_path):
    x = _specials((37, 53, 4), 2)
    nio.write_xyzv_exr(tmp_path / "ours.exr", x, dtype="half")
    spec = oiio.ImageSpec(53, 37, 4, oiio.HALF)
    spec.channelnames = ("X", "Y", "Z", "V")
    out = oiio.ImageOutput.create(str(tmp_path / "oiio.exr"))
    out.open(str(tmp_path / "oiio.exr"), spec)
    out.write_image(x)  # float32 handed to OIIO: its conversion to half
    out.close()

    def raw(p, fmt):
        inp = oiio.ImageInput.open(str(p))
        px = inp.read_image(0, 0, 0, 4, fmt)
        inp.close()
        return px

    np.testing.assert_array_equal(raw(tmp_path / "ours.exr", "half").view(np.uint16),
                                  raw(tmp_path / "oiio.exr", "half").view(np.uint16))
    got = nio.read_image(tmp_path / "oiio.exr").xyzv
    assert got.dtype == np.float32 and got.flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(got.view(np.uint32),
                                  np.asarray(raw(tmp_path / "oiio.exr", "float")).view(np.uint32))


def test_tall_half_scanline_file_read_in_bands_keeps_pixels_and_windows(tmp_path):
    rng = np.random.default_rng(9)
    x = (10.0 ** rng.uniform(-4, 3, (601, 37, 5))).astype(np.float16)  # 3 bands and a bit
    spec = oiio.ImageSpec(37, 601, 5, oiio.HALF)
    spec.channelnames = ("X", "Y", "Z", "V", "mask")
    spec.x, spec.y = 5, -7
    spec.full_x, spec.full_y, spec.full_width, spec.full_height = 0, 0, 50, 590
    spec.attribute("compression", "piz")
    p = str(tmp_path / "tall.exr")
    out = oiio.ImageOutput.create(p)
    out.open(p, spec)
    out.write_image(x)
    out.close()
    img = nio.read_image(p, nits=1.0)
    want = x.astype(np.float32)
    np.testing.assert_array_equal(img.xyzv, want[..., :4])
    np.testing.assert_array_equal(img.extra["mask"], want[..., 4])
    assert img.data_window == (5, -7, 37, 601)
    assert img.display_window == (0, 0, 50, 590)


@pytest.mark.parametrize("shape", [(40, 50, 4), (1, 1, 4)])
def test_half_write_counts_values_beyond_the_half_range(tmp_path, shape):
    x = np.full(shape, 0.5, np.float32)
    x.reshape(-1)[0] = np.nan  # NaN is not out of range
    warnings = nio.write_xyzv_exr(tmp_path / "ok.exr", x, dtype="half")
    assert not any("half-float range" in w for w in warnings)
    x.reshape(-1)[1:3] = [1e6, -7e4]  # two beyond ±65504 (and stored as ±inf)
    warnings = nio.write_xyzv_exr(tmp_path / "over.exr", x, dtype="half")
    assert [w for w in warnings if "2 values exceed the half-float range" in w]
    back = nio.read_image(tmp_path / "over.exr").xyzv.reshape(-1)
    assert back[1] == np.inf and back[2] == -np.inf and np.isnan(back[0])
