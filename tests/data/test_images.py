"""The eval transform: resize with the aspect ratio kept, then centre-crop; never squash."""

import struct
import zlib

import numpy as np
import pytest
import torch
from PIL import Image, ImageDraw, JpegImagePlugin

from adapt.data.images import FrameDataset, cover_size, load_rgb
from adapt.errors import BadImageError


def frame(path, width=960, height=540):
    """A grey frame with a white disc of radius 100 px at its centre and red bars at the far
    left and right, which a centre crop of a landscape frame to a square must remove."""
    im = Image.new("RGB", (width, height), (90, 90, 90))
    d = ImageDraw.Draw(im)
    cx, cy = width // 2, height // 2
    d.ellipse((cx - 100, cy - 100, cx + 100, cy + 100), fill=(255, 255, 255))
    d.rectangle((0, 0, 60, height), fill=(255, 0, 0))
    d.rectangle((width - 61, 0, width, height), fill=(255, 0, 0))
    im.save(path)
    return path


def naive(path, resized, box):
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB").resize(resized, Image.BILINEAR).crop(box))


def test_paper_recipe_keeps_the_aspect_ratio(tmp_path):
    path = frame(tmp_path / "f.png")
    got = np.asarray(load_rgb(path, (224, 224), 0.875))
    # short side 540 -> 256, long side 960 * 256 / 540 = 455.1 -> 455; centre 224 x 224
    left, top = (455 - 224) // 2, (256 - 224) // 2
    np.testing.assert_array_equal(got, naive(path, (455, 256), (left, top, left + 224, top + 224)))
    white = (got == 255).all(-1)
    rows, cols = np.nonzero(white)
    height, width = rows.max() - rows.min() + 1, cols.max() - cols.min() + 1
    # the disc stays round (a squash to 256 x 256 would make it 1.78x narrower than tall)
    # and keeps its 200 * 256 / 540 = 95 px diameter; it sits at the centre
    assert abs(height - width) <= 2 and abs(height - 200 * 256 / 540) <= 3
    assert abs(rows.mean() - 111.5) <= 1 and abs(cols.mean() - 111.5) <= 1
    # the red bars were outside the crop
    assert not ((got[..., 0] > 200) & (got[..., 1] < 60)).any()


def test_crop_ratio_one_crops_only_what_the_aspect_forces(tmp_path):
    path = frame(tmp_path / "f.png")
    got = np.asarray(load_rgb(path, (224, 224)))
    # short side to 224: 960 * 224 / 540 = 398.2 -> 398 wide
    left = (398 - 224) // 2
    np.testing.assert_array_equal(got, naive(path, (398, 224), (left, 0, left + 224, 224)))


@pytest.mark.parametrize(
    "size, crop_ratio, resized",
    [
        # landscape at the frame's aspect ratio: 400 / 960 > 224 / 540, the width decides
        ((224, 400), 1.0, (400, 225)),
        # portrait: 366 / 540 > 183 / 960, the height decides (320 / 0.875 = 365.7 -> 366)
        ((320, 160), 0.875, (651, 366)),
    ],
)
def test_non_square_sizes(tmp_path, size, crop_ratio, resized):
    path = frame(tmp_path / "f.png")
    h, w = size
    assert cover_size((960, 540), size, crop_ratio) == resized
    left, top = (resized[0] - w) // 2, (resized[1] - h) // 2
    got = np.asarray(load_rgb(path, size, crop_ratio))
    assert got.shape == (h, w, 3)
    np.testing.assert_array_equal(got, naive(path, resized, (left, top, left + w, top + h)))


def test_cover_size_never_rounds_below_the_target():
    for iw, ih in [(960, 540), (541, 960), (1000, 1001), (333, 777)]:
        for h, w in [(224, 224), (224, 400), (320, 160), (17, 31)]:
            for r in (1.0, 0.875, 0.5):
                cw, ch = cover_size((iw, ih), (h, w), r)
                assert cw >= round(w / r) and ch >= round(h / r)
                # one side is exactly its target: the smallest cover
                assert cw == round(w / r) or ch == round(h / r)


def test_jpeg_draft_never_decodes_below_the_cover(tmp_path, monkeypatch):
    path = tmp_path / "f.jpg"
    Image.open(frame(tmp_path / "f.png")).save(path, quality=95)
    decoded = []
    draft = JpegImagePlugin.JpegImageFile.draft

    def spy(self, mode, size):
        out = draft(self, mode, size)
        decoded.append(self.size)
        return out

    monkeypatch.setattr(JpegImagePlugin.JpegImageFile, "draft", spy)
    for size, r in [((224, 224), 0.875), ((224, 400), 1.0), ((100, 100), 1.0)]:
        got = load_rgb(path, size, r)
        assert got.size == (size[1], size[0])
        need = cover_size((960, 540), size, r)
        assert decoded[-1][0] >= need[0] and decoded[-1][1] >= need[1], (size, decoded[-1], need)
    # 100 x 100 needs only 178 x 100: libjpeg decodes at 1/4 scale (240 x 135)
    assert decoded[-1] == (240, 135)
    full = naive(path, (455, 256), (115, 16, 339, 240)).astype(float)
    assert np.abs(np.asarray(load_rgb(path, (224, 224), 0.875)).astype(float) - full).mean() < 4


def test_bad_crop_ratio():
    with pytest.raises(ValueError, match="crop_ratio must lie in"):
        cover_size((960, 540), (224, 224), 1.2)


def write_png16(stem, array):
    """``stem``.png, a 16-bit PNG of (H, W) grey or (H, W, 2 | 3 | 4) grey+alpha, RGB or RGBA
    values, written by hand: PIL writes 16-bit PNGs of grey frames only."""
    h, w = array.shape[:2]
    channels = 1 if array.ndim == 2 else array.shape[2]
    colour_type = {1: 0, 2: 4, 3: 2, 4: 6}[channels]
    # each row: filter byte 0 (none), then big-endian 16-bit samples
    raw = b"".join(b"\0" + row.astype(">u2").tobytes() for row in array)

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", w, h, 16, colour_type, 0, 0, 0)
    path = stem.with_suffix(".png")
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))
    return path


def write_pgm16(stem, grey):
    path = stem.with_suffix(".pgm")
    h, w = grey.shape
    path.write_bytes(f"P5 {w} {h} 65535\n".encode() + grey.astype(">u2").tobytes())
    return path


def pil16(suffix, dtype):
    """A writer of 16-bit grey frames through PIL itself."""

    def write(stem, grey):
        Image.fromarray(grey.astype(dtype)).save(stem.with_suffix(suffix))
        return stem.with_suffix(suffix)

    return write


# kind -> channels (None: grey), the writer, and the mode PIL reads the 16-bit file in
SIXTEEN_BIT = {
    "grey png": (None, pil16(".png", np.uint16), "I;16"),
    "grey tiff": (None, pil16(".tif", ">u2"), "I;16B"),
    "grey pgm": (None, write_pgm16, "I"),
    "grey+alpha png": (2, write_png16, "RGBA"),
    "rgb png": (3, write_png16, "RGB"),
    "rgba png": (4, write_png16, "RGBA"),
}


@pytest.mark.parametrize("kind", SIXTEEN_BIT)
def test_a_16_bit_frame_decodes_to_its_8_bit_twin(kind, tmp_path):
    channels, write16, mode = SIXTEEN_BIT[kind]
    shape = (24, 40) if channels is None else (24, 40, channels)
    # every 8-bit value, bright ones included: PIL's own convert clipped grey above 255 / 257
    v = np.random.default_rng(3).permutation(np.resize(np.arange(256), 24 * 40 * (channels or 1))).reshape(shape).astype(np.uint8)
    eight = tmp_path / "eight.png"
    Image.fromarray(v).save(eight)
    sixteen = write16(tmp_path / "sixteen", v.astype(np.uint32) * 257)
    with Image.open(sixteen) as im:
        assert im.mode == mode
    got, want = load_rgb(sixteen), load_rgb(eight)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    # the network sees the same tensors, at input size as well
    same = FrameDataset([eight, sixteen], (16, 16))
    assert torch.equal(same[0][0], same[1][0])
    # and grey is grey: each channel the 8-bit value
    if channels is None:
        np.testing.assert_array_equal(np.asarray(got), np.repeat(v[..., None], 3, axis=-1))


def test_16_bit_grey_keeps_the_high_byte_of_values_that_are_not_twins(tmp_path):
    grey = np.array([[0, 255, 256, 32767, 32768, 65280, 65535]], dtype=np.uint16)
    Image.fromarray(grey).save(tmp_path / "g.png")
    got = np.asarray(load_rgb(tmp_path / "g.png"))[0, :, 0]
    assert got.tolist() == [v // 256 for v in grey[0].tolist()] == [0, 0, 1, 127, 128, 255, 255]


def test_a_float_frame_of_0_to_1_decodes_to_its_8_bit_twin(tmp_path):
    v = np.random.default_rng(4).permutation(np.resize(np.arange(256), 24 * 40)).reshape(24, 40).astype(np.uint8)
    Image.fromarray(v).save(tmp_path / "eight.png")
    Image.fromarray(v.astype(np.float32) / 255).save(tmp_path / "float.tif")
    with Image.open(tmp_path / "float.tif") as im:
        assert im.mode == "F"
    np.testing.assert_array_equal(np.asarray(load_rgb(tmp_path / "float.tif")), np.asarray(load_rgb(tmp_path / "eight.png")))


@pytest.mark.parametrize(
    "values, found",
    [(np.full((4, 4), 200.0), "found 200..200"), (np.full((4, 4), -0.5), "found -0.5..-0.5"), (np.array([[0.5, np.nan]]), "found 0.5..0.5, and 1 NaN or inf")],
)
def test_a_float_frame_outside_0_to_1_is_refused_in_one_line(tmp_path, values, found):
    """Another scale (0..255, 0..65535, signed) would give other recall without a word."""
    path = tmp_path / "f.tif"
    Image.fromarray(values.astype(np.float32)).save(path)
    with pytest.raises(BadImageError) as e:
        load_rgb(path)
    message = str(e.value)
    assert len(message.splitlines()) == 1 and str(path) in message and "a float frame must hold values in 0..1" in message and found in message, message


def test_a_16_bit_image_in_memory_preprocesses_like_its_8_bit_twin():
    """adapt.load's and the deploy runtime's preprocessing of a decoded PIL image (a camera
    frame handed over in memory, a ROS CompressedImage) decode 16-bit grey by its high byte too."""
    from adapt.deploy.runtime import Preprocessing
    from adapt.models.adapted import Preprocess

    grey = np.random.default_rng(0).integers(0, 256, (24, 40), dtype=np.uint8)
    eight, sixteen = Image.fromarray(grey), Image.fromarray(grey.astype(np.uint16) * 257)
    assert sixteen.mode.startswith("I;16")
    torch_pre = Preprocess((16, 16))
    runtime_pre = Preprocessing((16, 16), 1.0, (0.485, 0.456, 0.406), (0.229, 0.224, 0.225))
    assert torch.equal(torch_pre(sixteen), torch_pre(eight))
    np.testing.assert_array_equal(runtime_pre(sixteen), runtime_pre(eight))
