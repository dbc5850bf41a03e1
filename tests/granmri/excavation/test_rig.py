"""granmri.excavation.rig: the rig's checks and its camera matrix for scaled photos."""

import numpy as np
import pytest

from granmri.excavation import ExcavationError, Rig


def test_rig_checks():
    with pytest.raises(ExcavationError, match="at least 3 markers"):
        Rig(width=45, rim_z=40, markers=((0, 1, 2),), marker_size=10, camera=(1, 1, 0, 0), image_size=(10, 10))
    rig = Rig(width=45, rim_z=40, markers=((0, 5, -8), (1, 60, -8), (2, 5, 53)), marker_size=10,
              camera=(1000, 1000, 599.5, 399.5), image_size=(1200, 800))
    K = rig.camera_matrix((400, 600))
    # half-size photo: f halves, and pixel centres at integers put cx at (599.5 + 0.5) / 2 - 0.5
    np.testing.assert_allclose([K[0, 0], K[1, 1], K[0, 2], K[1, 2]], [500, 500, 299.5, 199.5])
    with pytest.raises(ExcavationError, match="calibrated for 1200x800"):
        rig.camera_matrix((1200, 800))  # rotated without EXIF
    assert Rig.from_dict(rig.to_dict()) == rig
