"""granmri.excavation.photos: grey-scale photos refused, EXIF orientation applied."""

import numpy as np
import pytest

from granmri.excavation import ExcavationError, read_photo


def test_read_photo_grey_and_exif(tmp_path):
    from PIL import Image

    rng = np.random.default_rng(0)
    grey = rng.integers(0, 255, (40, 60), dtype=np.uint8)
    Image.fromarray(grey).save(tmp_path / "g.jpg", quality=90)
    with pytest.raises(ExcavationError, match="g.jpg: grey-scale"):
        read_photo(tmp_path / "g.jpg")
    Image.fromarray(np.dstack([grey] * 3)).save(tmp_path / "g3.png")
    with pytest.raises(ExcavationError, match="grey-scale"):
        read_photo(tmp_path / "g3.png")
    # a colour photo stored rotated with an EXIF orientation tag comes back upright
    rgb = np.zeros((40, 60, 3), np.uint8)
    rgb[:, :20] = (200, 30, 30)
    rgb[:, 20:] = (30, 30, 200)
    im = Image.fromarray(rgb)
    ex = im.getexif()
    ex[0x0112] = 6  # "rotate 90 CW to display"
    im.transpose(Image.Transpose.ROTATE_90).save(tmp_path / "r.jpg", exif=ex, quality=95)
    back = read_photo(tmp_path / "r.jpg")
    assert back.shape == (40, 60, 3)
    assert back[20, 5, 2] > 150 and back[20, 50, 0] > 150  # BGR: red left, blue right
    with pytest.raises(FileNotFoundError, match="nope.jpg"):
        read_photo(tmp_path / "nope.jpg")


def test_read_photo_sensor_frame_ignores_the_exif_tag(tmp_path):
    from PIL import Image

    rgb = np.zeros((40, 60, 3), np.uint8)
    rgb[:, :20] = (200, 30, 30)
    rgb[:, 20:] = (30, 30, 200)
    im = Image.fromarray(rgb)
    ex = im.getexif()
    ex[0x0112] = 8
    im.save(tmp_path / "t.jpg", exif=ex, quality=95)  # pixels as the sensor took them, tag "rotate 90 CCW"
    assert read_photo(tmp_path / "t.jpg").shape == (60, 40, 3)  # shown upright
    raw = read_photo(tmp_path / "t.jpg", sensor_frame=True)
    assert raw.shape == (40, 60, 3) and raw[20, 5, 2] > 150 and raw[20, 50, 0] > 150


def test_truncated_jpeg_is_refused_by_name(tmp_path):
    """A truncated JPEG decoded with its lower part grey and was reported as
    'found markers []'; now the photo is named as truncated."""
    from PIL import Image

    rng = np.random.default_rng(1)
    Image.fromarray(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)).save(tmp_path / "p.jpg", quality=90)
    data = (tmp_path / "p.jpg").read_bytes()
    assert read_photo(tmp_path / "p.jpg").shape == (120, 160, 3)  # the whole photo is read
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 2])
    with pytest.raises(ExcavationError, match=r"cut.jpg: truncated JPEG"):
        read_photo(tmp_path / "cut.jpg")
