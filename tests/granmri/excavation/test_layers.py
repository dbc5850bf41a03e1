"""granmri.excavation.layers: the layer table and its errors, naming the line."""

import numpy as np
import pytest

from granmri.excavation import ExcavationError, read_layers


def _photos(tmp_path):
    for n in ("a.jpg", "b.jpg", "c.jpg"):
        (tmp_path / n).write_bytes(b"x")


def test_read_layers(tmp_path):
    _photos(tmp_path)
    good = tmp_path / "layers.csv"
    good.write_text("photo,z_mm,S_mm\na.jpg,10,55\nb.jpg,8.5,55\nc.jpg,7,\n")
    t = read_layers(good)
    assert list(t["z_mm"]) == [10, 8.5, 7] and np.isnan(t["S_mm"].iloc[2])


@pytest.mark.parametrize("text, error, match", [
    ("photo,z_mm,S_mm\na.jpg,10,55\nzz.jpg,8,55\n", FileNotFoundError, r"line 3: photo .*zz.jpg is listed but missing"),
    ("photo,z_mm\na.jpg,10\nb.jpg,8\nc.jpg,8\n", ExcavationError, r"line 4: z_mm = 8 repeats line 3"),
    ("photo,z_mm\na.jpg,10\nb.jpg,8\nc.jpg,9\n", ExcavationError, r"line 4: z_mm = 9 is out of order"),
    ("file,z\na.jpg,1\n", ExcavationError, "missing column 'photo'"),
], ids=["missing photo", "repeated height", "out of order", "missing column"])
def test_read_layers_errors(tmp_path, text, error, match):
    _photos(tmp_path)
    bad = tmp_path / "bad.csv"
    bad.write_text(text)
    with pytest.raises(error, match=match):
        read_layers(bad)


def test_photo_in_the_folder_but_not_listed_is_refused(tmp_path):
    """A photo left out of layers.csv used to be ignored: a layer silently missing."""
    _photos(tmp_path)
    (tmp_path / "preview.png").write_bytes(b"x")  # another file type is not a layer photo
    t = tmp_path / "layers.csv"
    t.write_text("photo,z_mm\na.jpg,10\nc.jpg,7\n")
    with pytest.raises(ExcavationError, match=r"layers.csv: photos in .* are not listed: b.jpg; add a line"):
        read_layers(t)


def test_empty_height_names_the_line_not_numpy(tmp_path):
    _photos(tmp_path)
    t = tmp_path / "layers.csv"
    t.write_text("photo,z_mm\na.jpg,10\nb.jpg,\nc.jpg,7\n")
    with pytest.raises(ExcavationError, match=r"line 3: z_mm is empty; expected the layer height in mm$"):
        read_layers(t)
    t.write_text("photo,z_mm\na.jpg,10\nb.jpg,abc\nc.jpg,7\n")
    with pytest.raises(ExcavationError, match=r"line 3: z_mm = 'abc' is not a number"):
        read_layers(t)
