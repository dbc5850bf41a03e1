"""granmri.excavation on inputs built in the test (no renderer): boundary reading,
stitching, zone fits, the layer table and photo checks."""

import numpy as np
import pandas as pd
import pytest
from scipy.special import erf

from granmri.excavation import (Classification, ExcavationError, Palette, Rectified, Rig, bin_profile,
                                classify, estimate_shear, estimate_x0, layer_profile, layer_zones,
                                read_layers, read_photo, stitch)


def _grid(nx=600, ny=100, res=0.1, x_lo=0.0):
    x = x_lo + (np.arange(nx) + 0.5) * res
    y = (np.arange(ny) + 0.5) * res
    return x, y


def _soft_step(x, y, xb_of_y):
    """Exact area fraction of upstream colour in each pixel for a boundary x_b(y)."""
    res = x[1] - x[0]
    left = x[None, :] - res / 2
    return np.clip((xb_of_y(y)[:, None] - left) / res, 0.0, 1.0)


def _classification(up):
    side = np.where(up >= 0.5, 0, 1).astype(np.int8)
    vis = np.ones(up.shape, bool)
    pal = Palette(centers=np.array([[0.0, 0.0], [0.33, 0.33]]), side=(0, 1), names=("a", "b"))
    return Classification(labels=side.astype(np.int16), side=side, palette=pal, unknown_fraction=0.0,
                          visible=vis, up=up.astype(np.float32))


def test_layer_profile_sub_pixel_on_exact_area_fractions():
    x, y = _grid()
    xb = lambda yy: 23.0 + 0.037 * yy + 0.013  # noqa: E731  (not on the pixel grid)
    c = _classification(_soft_step(x, y, xb))
    p = layer_profile(c, x, y, x0=20.0, S=10.0)
    assert (p["flag"] == "ok").all()
    np.testing.assert_allclose(p["x_b"], xb(y), atol=1e-6)
    np.testing.assert_allclose(p["D"], (xb(y) - 20.0) / 10.0, atol=1e-7)


def test_layer_profile_unbiased_for_a_randomly_smeared_boundary():
    # grains of 0.4 mm decide their colour against x_b + N(0, 0.6 grain): the mean of the
    # row estimates must be x_b within its statistical error
    rng = np.random.default_rng(1)
    x, y = _grid(nx=800, ny=400, res=0.1)
    a = 0.4
    gx = np.arange(0, 80, a) + a / 2
    gy = np.arange(0, 40, a) + a / 2
    GX, GY = np.meshgrid(gx, gy)
    up_grain = (GX + rng.normal(0, 0.6 * a, GX.shape)) < 41.3
    ix = np.clip((x / a).astype(int), 0, len(gx) - 1)
    iy = np.clip((y / a).astype(int), 0, len(gy) - 1)
    side = np.where(up_grain[np.ix_(iy, ix)], 0, 1).astype(np.int8)
    p = layer_profile(side, x, y, x0=30.0, S=20.0)
    # 100 independent grain rows, each with ~sqrt(#mixed grains) * a scatter
    err = p["x_b"].std() / np.sqrt(len(gy))
    assert abs(p["x_b"].mean() - 41.3) < max(4 * err, 0.02)


def test_layer_profile_two_steps_and_unknown_pixels():
    # a closed-cell layer below the apex: D = 1 in the middle, 0 at both walls
    x, y = _grid(nx=1000, ny=450, res=0.1)
    D = lambda yy: 0.5 * (erf((yy - 8.0) / 2.0) - erf((yy - 37.0) / 2.0))  # noqa: E731
    up = _soft_step(x, y, lambda yy: 30.0 + 55.0 * D(yy))
    up[:, ::7] = np.nan  # every 7th column unusable (dark gaps): imputed by the coarse split
    c = _classification(np.nan_to_num(up, nan=0.5))
    c = Classification(labels=c.labels, side=np.where(np.isnan(up), -1, c.side).astype(np.int8),
                       palette=c.palette, unknown_fraction=0.14, visible=c.visible, up=up.astype(np.float32))
    p = layer_profile(c, x, y, x0=30.0, S=55.0)
    ok = p["flag"] == "ok"
    assert ok.mean() > 0.99
    # an unusable column shifts a row's estimate by at most its share of one pixel
    assert np.max(np.abs(p.loc[ok, "D"] - D(p.loc[ok, "y"]))) < 0.1 / 55.0 + 1e-6
    z = layer_zones(bin_profile(p, np.linspace(0, 45, 91)), width=45.0)
    assert list(z["part"]) == ["left", "right"]
    assert z["ok"].all()
    assert abs(z["center"].iloc[0] - 8.0) < 0.05 and abs(z["center"].iloc[1] - 37.0) < 0.05
    assert abs(z["width"].iloc[0] - 2.0) < 0.1


def test_boundary_leaving_the_view_is_flagged_not_guessed():
    x, y = _grid(nx=600, ny=200)  # view 0..60 mm
    xb = lambda yy: np.where(yy < 10, 40.0, 75.0)  # noqa: E731  second half beyond the view
    c = _classification(_soft_step(x, y, xb))
    p = layer_profile(c, x, y, x0=30.0, S=50.0)
    inside = p["y"] < 9.5
    assert (p.loc[inside, "flag"] == "ok").all()
    np.testing.assert_allclose(p.loc[inside, "D"], 0.2, atol=1e-6)
    far = p["y"] > 10.5
    assert (p.loc[far, "flag"] == "beyond_right").all()
    assert p.loc[far, "x_b"].isna().all()


def test_hidden_rows():
    x, y = _grid(nx=300, ny=100)
    side = np.where(x[None, :] < 12.0, 0, 1).astype(np.int8).repeat(100, 0)
    side[:30] = -1  # behind the wall
    p = layer_profile(side, x, y, x0=10.0, S=10.0)
    assert (p["flag"][:30] == "hidden").all() and p["x_b"][:30].isna().all()
    np.testing.assert_allclose(p["D"][30:], 0.2, atol=1e-9)


def test_x0_and_shear_estimates():
    rng = np.random.default_rng(0)
    xb = np.concatenate([30 + rng.normal(0, 0.2, 500), 85 + rng.normal(0, 0.2, 500), rng.uniform(30, 85, 300)])
    x0 = estimate_x0(xb)
    assert abs(x0 - 30.0) < 0.1
    assert abs(estimate_shear(xb, x0) - 55.0) < 0.2
    with pytest.raises(ExcavationError, match="S_mm"):
        estimate_shear(np.full(10, 30.0), 30.0)


def _profile(y, D):
    return pd.DataFrame({"y": y, "D": D, "x_b": D, "x_b_err": 0.1, "D_err": 0.01, "valid_frac": 1.0, "flag": "ok"})


def test_stitch_interpolates_between_layers_only():
    y = np.arange(0.05, 10, 0.1)
    zs = [8.0, 5.0, 2.0, 1.0]  # excavation order (top first)
    f = lambda yy, zz: 0.1 * zz + 0.01 * yy  # noqa: E731  linear: both methods exact
    profs = [_profile(y, f(y, z)) for z in zs]
    profs[1].loc[profs[1]["y"] > 5, "D"] = np.nan  # half of the z=5 layer hidden
    for method in ("linear", "pchip"):
        ds = stitch(profs, zs, dy=0.5, dz=0.5, width=10.0, method=method)
        assert ds.z.values[0] == 1.0 and ds.z.values[-1] == 8.0
        Y, Z = np.meshgrid(ds.y.values, ds.z.values)
        good = np.isfinite(ds.D.values)
        assert good.all()  # the hidden half is bridged from z=2 to z=8 (no max_gap)
        # bin averages of a linear function = value at the bin centre
        np.testing.assert_allclose(ds.D.values, f(Y, Z), atol=1e-9)
    ds = stitch(profs, zs, dy=0.5, dz=0.5, width=10.0, max_gap=4.0, method="linear")
    gap = (ds.y.values[None, :] > 5) & (ds.z.values[:, None] > 2) & (ds.z.values[:, None] < 8)
    assert np.isnan(ds.D.values[gap]).all()
    assert np.isfinite(ds.D.values[~gap]).all()
    # count: rows of the layers used (5 rows per 0.5 mm bin; two layers between heights)
    assert ds["count"].sel(z=8.0).values[0] == 5
    assert ds["count"].values[1, 0] == 10


def test_stitch_never_extrapolates():
    y = np.arange(0.05, 4, 0.1)
    profs = [_profile(y, np.full(y.size, 0.3)), _profile(y, np.full(y.size, 0.7))]
    ds = stitch(profs, [3.0, 6.0], grid=(np.array([1.0, 2.0]), np.array([0.0, 3.0, 4.5, 6.0, 9.0])),
                method="linear")
    D = ds.D.values[:, 0]
    assert np.isnan(D[0]) and np.isnan(D[-1])
    np.testing.assert_allclose(D[1:4], [0.3, 0.5, 0.7])
    with pytest.raises(ValueError, match="repeated"):
        stitch(profs, [3.0, 3.0])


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


def test_classify_rejects_a_layer_of_unknown_colours():
    img = np.zeros((50, 100, 3), np.uint8)
    img[:] = (40, 160, 40)  # green: in no palette
    rect = Rectified(image=img, visible=np.ones((50, 100), bool), x=np.arange(100) * 0.1, y=np.arange(50) * 0.1,
                     res=0.1, z=5.0, marker_rms_mm=0.0, marker_max_mm=0.0, markers_found=(), name="green.jpg")
    pal = Palette.from_colors({"darkblue": 0, "white": 1})
    with pytest.raises(ExcavationError, match="green.jpg: 100% of the visible layer matches no colour"):
        classify(rect, pal)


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
