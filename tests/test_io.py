"""finger3d.io: one conversion of any input to float32 grey, clear read errors, atomic writes."""
from __future__ import annotations

import io
import os

import numpy as np
import pytest
from PIL import Image

from finger3d.errors import ImageDecodeError, ImageSizeError, InputNotFoundError, OutputError
from finger3d.io import (as_float_image, atomic_path, check_writable_dir, decode_image, encode_png,
                         load_image, read_image, save_npy_atomic, save_npz_atomic, write_bytes_atomic,
                         write_json_atomic)


def _grey(h=80, w=96):
    return (np.arange(h * w).reshape(h, w) % 256).astype(np.uint8)


@pytest.mark.parametrize("dtype,scale", [(np.uint8, 255), (np.uint16, 65535), (np.int32, 2**31 - 1)])
def test_integers_divide_by_dtype_max(dtype, scale):
    a = np.array([[0, scale // 2, scale]], dtype=dtype)
    out = as_float_image(a)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, [[0.0, (scale // 2) / scale, 1.0]], atol=1e-6)


def test_float_in_unit_range_kept_and_8bit_float_rescaled():
    np.testing.assert_allclose(as_float_image(np.array([[0.0, 0.25, 1.0]])), [[0, 0.25, 1]])
    np.testing.assert_allclose(as_float_image(np.array([[0.0, 127.5, 255.0]])), [[0, 0.5, 1]])


def test_colour_uses_bt601_weights_and_alpha_is_ignored():
    rgb = np.zeros((2, 2, 3), np.uint8)
    rgb[..., 1] = 255
    np.testing.assert_allclose(as_float_image(rgb), 0.587, atol=1e-3)
    rgba = np.dstack([rgb, np.zeros((2, 2), np.uint8)])
    np.testing.assert_allclose(as_float_image(rgba), 0.587, atol=1e-3)


@pytest.mark.parametrize("bad", [np.zeros((4, 4, 5)), np.zeros((2, 2, 2, 2)),
                                 np.array([[np.nan, 0.0]]), np.array([["a", "b"]])])
def test_unusable_arrays_raise_decode_error(bad):
    with pytest.raises(ImageDecodeError):
        as_float_image(bad)


@pytest.mark.parametrize("fmt,suffix", [("PNG", ".png"), ("JPEG", ".jpg"), ("BMP", ".bmp"),
                                        ("TIFF", ".tif")])
def test_every_format_reads_back(tmp_path, fmt, suffix):
    img = _grey()
    p = tmp_path / f"x{suffix}"
    Image.fromarray(img).save(p, format=fmt)
    out = read_image(p)
    assert out.shape == img.shape and out.dtype == np.float32
    tol = 0.05 if fmt == "JPEG" else 1e-6
    np.testing.assert_allclose(out, img / 255.0, atol=tol)


def test_16bit_png_and_colour_jpeg(tmp_path):
    img16 = (np.arange(80 * 96).reshape(80, 96) * 8).astype(np.uint16)
    p = tmp_path / "x16.png"
    p.write_bytes(encode_png(img16))
    np.testing.assert_allclose(read_image(p), img16 / 65535.0, atol=1e-6)
    rgb = np.dstack([_grey()] * 3)
    q = tmp_path / "c.jpg"
    Image.fromarray(rgb).save(q)
    assert read_image(q).shape == (80, 96)


def test_read_errors_name_the_file(tmp_path):
    with pytest.raises(InputNotFoundError, match="no such file") as e:
        read_image(tmp_path / "nope.png")
    assert "nope.png" in str(e.value)
    with pytest.raises(InputNotFoundError, match="directory"):
        read_image(tmp_path)
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(ImageDecodeError, match="empty"):
        read_image(tmp_path / "empty.png")
    with pytest.raises(ImageDecodeError, match="not a readable image"):
        decode_image(b"hello world, not an image", "t.png")


def test_size_limits(tmp_path):
    with pytest.raises(ImageSizeError, match="smaller"):
        load_image(np.zeros((16, 16), np.uint8))
    big = np.zeros((200, 300), np.uint8)
    with pytest.raises(ImageSizeError, match="above the limit"):
        load_image(big, max_megapixels=0.05)
    p = tmp_path / "big.png"
    Image.fromarray(big).save(p)
    with pytest.raises(ImageSizeError, match="above the limit"):
        read_image(p, max_megapixels=0.05)
    assert load_image(big, max_megapixels=0.1)[0].shape == (200, 300)


def test_load_image_returns_name_for_paths_only(tmp_path):
    p = tmp_path / "a.png"
    Image.fromarray(_grey()).save(p)
    assert load_image(p)[1] == str(p)
    assert load_image(_grey())[1] is None


def test_encode_png_dpi_and_text_read_back():
    im = Image.open(io.BytesIO(encode_png(np.full((70, 70), 0.5, np.float32), dpi=500,
                                          text={"k": "v"})))
    assert tuple(round(d) for d in im.info["dpi"]) == (500, 500)
    assert im.text["k"] == "v"


def test_atomic_writers_leave_no_temporary_file(tmp_path):
    write_bytes_atomic(tmp_path / "a.bin", b"abc")
    write_json_atomic(tmp_path / "a.json", {"x": np.float32(1.5), "p": tmp_path})
    save_npz_atomic(tmp_path / "a.npz", x=np.arange(3))
    save_npy_atomic(tmp_path / "a.npy", np.arange(3))
    assert sorted(os.listdir(tmp_path)) == ["a.bin", "a.json", "a.npy", "a.npz"]
    assert np.load(tmp_path / "a.npy").tolist() == [0, 1, 2]


def test_failed_atomic_write_keeps_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["a.txt"]


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match="not writable"):
        check_writable_dir(blocker / "sub")
    with pytest.raises(OutputError):
        write_bytes_atomic(blocker / "sub" / "a.bin", b"x")


def test_huge_float_values_are_refused_without_warnings():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for a in (np.full((70, 70), 1e300), np.full((70, 70, 3), 1e300), np.full((70, 70), np.inf)):
            with pytest.raises(ImageDecodeError):
                as_float_image(a)
        with pytest.raises(ImageDecodeError, match="unsupported pixel type"):
            as_float_image(np.zeros((70, 70), np.complex64))


def test_atomic_files_get_the_usual_permissions(tmp_path):
    import stat

    p = write_bytes_atomic(tmp_path / "a.bin", b"x")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask


def test_exif_orientation_is_applied(tmp_path):
    img = np.zeros((80, 120), np.uint8)
    img[:10, :] = 255  # a bright band at the top
    im = Image.fromarray(img)
    exif = Image.Exif()
    exif[0x0112] = 6  # "rotate 90 CW to display"
    p = tmp_path / "phone.jpg"
    im.save(p, exif=exif.tobytes(), quality=95)
    out = read_image(p)
    assert out.shape == (120, 80)
    assert out[:, -10:].mean() > 0.8  # the band is on the right once displayed upright
