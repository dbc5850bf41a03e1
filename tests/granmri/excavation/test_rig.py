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


def _rig(**kw):
    d = dict(width=45, rim_z=40, markers=((0, 5, -8), (1, 60, -8), (2, 5, 53)), marker_size=10,
             camera=(1000, 1000, 599.5, 399.5), image_size=(1200, 800))
    d.update(kw)
    return Rig(**d)


def test_distortion_read_validated_saved(tmp_path):
    from granmri.excavation import load_rig, save_rig

    pin = _rig()
    assert not pin.has_distortion and pin.distortion_coeffs() is None
    assert "distortion" not in pin.to_dict() and "calibration" not in pin.to_dict()  # pinhole files as before
    lens = _rig(distortion=(-0.1, 0.02, 1e-4, -2e-4, 0.0), calibration={"board": "chessboard:9x6:25", "rms_px": 0.1})
    save_rig(lens, tmp_path / "rig.json")
    back = load_rig(tmp_path / "rig.json")
    assert back == lens and back.calibration == lens.calibration
    np.testing.assert_array_equal(back.distortion_coeffs(), [-0.1, 0.02, 1e-4, -2e-4, 0.0])
    # four coefficients: k3 = 0
    assert _rig(distortion=(-0.1, 0.02, 0, 0)).distortion == (-0.1, 0.02, 0.0, 0.0, 0.0)
    # scaling the photo rescales K, never the (normalized) distortion coefficients
    K = lens.camera_matrix((400, 600))
    assert K[0, 0] == 500 and lens.distortion == back.distortion
    with pytest.raises(ExcavationError, match="'distortion' must be"):
        _rig(distortion=(-0.1, 0.02, 0))
    with pytest.raises(ExcavationError, match="'distortion' must be"):
        _rig(distortion=(np.nan, 0, 0, 0, 0))
    # a radial term that folds the image back before the photo's corner (r_d = 0.72 there; with
    # k1 = -0.3 r_d peaks at 0.70)
    with pytest.raises(ExcavationError, match="folds the image back"):
        _rig(distortion=(-0.3, 0.0, 0, 0, 0))
    _rig(distortion=(-0.2, 0.0, 0, 0, 0))  # a strong barrel that stays monotonic out to the corner is fine


def test_unknown_key_is_an_error(tmp_path):
    import json

    from granmri.excavation import load_rig

    d = _rig().to_dict()
    d["distortion_k1"] = -0.1
    (tmp_path / "r.json").write_text(json.dumps(d))
    with pytest.raises(ExcavationError, match=r"r.json: unknown key\(s\) \['distortion_k1'\]"):
        load_rig(tmp_path / "r.json")
    # the distortion appended to the camera is refused, pointing at the 'distortion' key
    d = _rig().to_dict()
    d["camera"] = d["camera"] + [-0.1, 0.02, 0, 0, 0]
    (tmp_path / "r.json").write_text(json.dumps(d))
    with pytest.raises(ExcavationError, match="r.json: 'camera' must be .*'distortion'"):
        load_rig(tmp_path / "r.json")
    d = _rig().to_dict()
    d["distortion"] = [-0.1, "x", 0, 0]
    (tmp_path / "r.json").write_text(json.dumps(d))
    with pytest.raises(ExcavationError, match="r.json"):
        load_rig(tmp_path / "r.json")
