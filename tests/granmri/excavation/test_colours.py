"""granmri.excavation.colours: a layer of colours the palette lacks is an error naming
the photo."""

import numpy as np
import pytest

from granmri.excavation import ExcavationError, Palette, Rectified, classify


def test_classify_rejects_a_layer_of_unknown_colours():
    img = np.zeros((50, 100, 3), np.uint8)
    img[:] = (40, 160, 40)  # green: in no palette
    rect = Rectified(image=img, visible=np.ones((50, 100), bool), x=np.arange(100) * 0.1, y=np.arange(50) * 0.1,
                     pixel_size=0.1, z=5.0, marker_rms_mm=0.0, marker_max_mm=0.0, markers_found=(), name="green.jpg")
    pal = Palette.from_colors({"darkblue": 0, "white": 1})
    with pytest.raises(ExcavationError, match="green.jpg: 100% of the visible layer matches no colour"):
        classify(rect, pal)
