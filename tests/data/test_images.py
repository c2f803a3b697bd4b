"""The eval transform: resize with the aspect ratio kept, then centre-crop; never squash."""

import numpy as np
import pytest
from PIL import Image, ImageDraw, JpegImagePlugin

from adapt.data.images import cover_size, load_rgb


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
