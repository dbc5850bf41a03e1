"""Synthetic excavation photos: the renderer's truth, and the analysis end to end on small
photos, including the awkward inputs of issue 6 (hidden marker, boundary out of view,
another material's colours, grey-scale and EXIF-rotated photos)."""

import cv2
import numpy as np
import pytest

from data_synthetic.excavation import (Camera, demo_field, layer_heights, layer_texture,
                                       render_layers, score, truth_boundary)
from granmri.excavation import (ExcavationError, analyze, classify, layer_profile, learn_palette, read_photo,
                                rectify, save_rig)
from model import load_scene

SMALL = Camera(image_size=(900, 600))


EXC_SEED = 3  # render seed of the module's photos; benchmarks/bench_test_tolerances.py varies it over 0..9


def render_closed(seed=EXC_SEED):
    """closed_h10's demo field photographed at 4 layers (two glass layers, brown/grey, above two
    corundum layers, dark blue/white): (scene, field, photos, layers, truth)."""
    scene = load_scene("closed_h10")
    field = demo_field(scene)
    r = render_layers(field, scene, seed=seed, z=[24.0, 15.0, 7.0, 2.5], S=55.0, camera=SMALL)
    return scene, field, r.photos, r.layers, r.truth


@pytest.fixture(scope="module")
def closed():
    return render_closed()


def _decode(b):
    return cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)


def _write(tmp_path, photos, layers, truth, names=None):
    d = tmp_path / "photos"
    d.mkdir(exist_ok=True)
    for n, p in zip(layers["photo"], photos):
        (d / n).write_bytes(p)
    layers.to_csv(tmp_path / "layers.csv", index=False)
    save_rig(truth.rig, tmp_path / "rig.json")
    return d


def layer_gaps(seed):
    """layer_heights for 20, 22 and 25 layers in a 40 mm cell, one rng of seed ``seed``:
    the heights of each and ``gap_sd`` the smallest standard deviation of their gaps (mm).
    Also used by benchmarks/bench_test_tolerances.py."""
    rng = np.random.default_rng(seed)
    zs = [layer_heights(rng, n, 40.0) for n in (20, 22, 25)]
    return zs, float(min(np.std(-np.diff(z)) for z in zs))


def test_layer_heights_uneven_and_apart():
    """Bar of the gaps' spread: docs/test-tolerances.md row "layer heights ..."."""
    zs, gap_sd = layer_gaps(0)
    for n, z in zip((20, 22, 25), zs):
        assert len(z) == n and np.all(np.diff(z) < 0)  # excavation order
        gaps = -np.diff(z)
        assert gaps.min() >= 1.0 - 1e-9
        assert z.min() >= 1.0 and z.max() <= 38.5
    assert gap_sd > 0.223  # 4-sigma bound 0.2222 rounded toward the mean (was 0.22; before that 0.1) (uniform gaps of 1-2.2 mm: 0.35, less where rescaled to fit)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="do not fit"):
        layer_heights(rng, 40, 20.0)


def test_truth_boundary_follows_the_field():
    scene = load_scene("closed_h10")
    f = demo_field(scene)
    y = np.array([0.3, 22.5, 44.7])
    tb = truth_boundary(f, 5.0, y, 30.0, 55.0)
    xb, D = tb.x_b, tb.D
    Dref = f["D"].interp(z=5.0, y=np.clip(y, f.y.values[0], f.y.values[-1])).values
    np.testing.assert_allclose(D, Dref, atol=1e-9)
    np.testing.assert_allclose(xb, 30 + 55 * Dref)


def test_texture_boundary_is_unbiased():
    """docs/test-tolerances.md rows "layer texture ..." (salts 0..9)."""
    mean, sd = texture_boundary_errors(5)
    # each row crosses ~50 grains; its mixing zone has a handful: the mean is one over ~50
    # grain rows (0.21 / sqrt(50) = 0.03); over salts 0..9 the mean is 0.000 +- 0.024 and the
    # sd 0.215 +- 0.017 mm; bars |mean| + 4 sd and mean + 4 sd (they were 0.06, 2 sigma, and 0.6)
    assert abs(mean) < 0.095
    assert sd < 0.28


def texture_boundary_errors(salt):
    """(mean, sd) over 400 rows of (upstream colour area / pixel row - x_b) (mm) of a layer
    texture with the given ``salt``: the area of upstream colour in each row integrates to
    x_b (the smear is symmetric)."""
    pixel_size = 0.05
    ny, nx = 400, 1200
    ys = (np.arange(ny) + 0.5) * pixel_size
    xb = 28.0 + 0.2 * ys
    up_c, dn_c = np.array([0.0, 0.0, 1.0], np.float32), np.array([1.0, 1.0, 1.0], np.float32)
    tex = layer_texture(xb, [(0.4, (up_c, dn_c), False)], np.zeros(ny, int), 0.0, nx, ny, pixel_size, salt=salt)
    up = tex[..., 0] < 0.5 * tex[..., 2]  # blue grains (gaps keep the hue)
    est = up.sum(axis=1) * pixel_size
    return float(np.mean(est - xb)), float(np.std(est - xb))


def test_markers_and_rectification_accuracy(closed):
    """docs/test-tolerances.md rows "excavation photos ..." (render seeds 0..9)."""
    found, rms, err = marker_errors(closed)
    assert found
    # 0.0513 +- 0.0023 and 0.0236 +- 0.0031 mm over render seeds 0..9: bars mean + 4 sd (were 0.1)
    assert rms < 0.0606 and err < 0.0358, (rms, err)  # 4-sigma bounds 0.06065, 0.03589 (were 0.061, 0.036)


def marker_errors(closed):
    """(all six markers found in every photo?, largest marker RMS (mm), largest error (mm) of
    the true corner pixels mapped by the estimated rim homography)."""
    scene, field, photos, layers, truth = closed
    rig = truth.rig
    tm = truth.markers
    found, rms, worst = True, 0.0, 0.0
    for i, b in enumerate(photos):
        img = _decode(b)
        r = rectify(img, rig, float(layers["z_mm"][i]), name=layers["photo"][i])
        found = found and r.markers_found == (0, 1, 2, 3, 4, 5)
        rms = max(rms, r.marker_rms_mm)
        # the true corner pixels, mapped by the estimated rim homography, land within 0.1 mm
        m = tm[tm["photo"] == layers["photo"][i]]
        R, _ = cv2.Rodrigues(r.pose[0])
        K = rig.camera_matrix(img.shape)
        H0 = K @ np.column_stack([R[:, 0], R[:, 1], r.pose[1]])
        xy = cv2.perspectiveTransform(m[["u_px", "v_px"]].to_numpy().reshape(-1, 1, 2), np.linalg.inv(H0))
        err = np.hypot(xy[:, 0, 0] - m["x_mm"], xy[:, 0, 1] - m["y_mm"])
        worst = max(worst, float(err.max()))
    return found, rms, worst


def analyze_closed(closed, tmp_path):
    """(result, score) of the analysis of the photos of ``closed`` written to ``tmp_path``."""
    scene, field, photos, layers, truth = closed
    d = _write(tmp_path, photos, layers, truth)
    res = analyze(d, tmp_path / "layers.csv", progress=False)
    return res, score(res, truth)


def test_end_to_end_small_photos(closed, tmp_path):
    """docs/test-tolerances.md rows "excavation photos ..." (render seeds 0..9)."""
    scene, field, photos, layers, truth = closed
    res, s = analyze_closed(closed, tmp_path)
    # over render seeds 0..9: |x0 - 30| 0.043 +- 0.030 mm, marker 0.0236 +- 0.0031 mm, D RMS
    # 0.0105 +- 0.0018, zone centre 0.077 +- 0.031 mm; bars mean + 4 sd (were 0.3, 0.1, 0.02, 0.3)
    assert abs(res.x0 - 30.0) < 0.16
    assert s.marker_err_max_mm < 0.0358  # 4-sigma bound 0.03589 (was 0.036)
    assert s.D_rms_max < 0.0178, s.per_layer  # 4-sigma bound 0.01782 (was 0.018)
    assert s.zone_err_max_mm < 0.2, s.per_layer
    # 4 layers 4.5-9 mm apart are too few to stitch (the pipeline test uses 20); at the
    # layers' own heights the stitched field is the measured profile
    for _, lay in layers.iterrows():
        row = res.field["D"].sel(z=lay["z_mm"]).values
        b = res.binned[int(np.flatnonzero(res.layers["photo"] == lay["photo"])[0])]
        np.testing.assert_allclose(row, b["D"].to_numpy(), atol=1e-9)
    # 4 layers of two materials: the palette found both pairs of colours, sides right
    C = np.asarray(res.palette.centers)

    def side_near(rg):
        d = np.hypot(*(C - np.asarray(rg)).T)
        assert d.min() < 0.06, (rg, C)
        return res.palette.side[int(np.argmin(d))]

    assert side_near((0.0, 0.0)) == 0  # dark blue upstream (linear-light chromaticity)
    assert side_near((1 / 3, 1 / 3)) == 1  # white / grey downstream
    assert side_near((0.87, 0.07)) == 0  # brown upstream


def other_colours_error(closed, check_refusal=False):
    """The largest |D - truth| of the glass layer (layer_01) of ``closed`` (render_closed)
    read with the palette learned from all layers, the two corundum layers and it.  With
    ``check_refusal`` first checks that the corundum layers' palette alone refuses it.
    Also used by benchmarks/bench_test_tolerances.py."""
    scene, field, photos, layers, truth = closed
    rig = truth.rig
    rects = [rectify(_decode(photos[i]), rig, float(layers["z_mm"][i]), name=layers["photo"][i]) for i in (2, 3)]
    glass = rectify(_decode(photos[0]), rig, float(layers["z_mm"][0]), name=layers["photo"][0])
    if check_refusal:
        corundum_only = learn_palette(rects)
        with pytest.raises(ExcavationError, match=r"layer_01.jpg: \d+% of the visible layer matches no colour"):
            classify(glass, corundum_only)
    # learned from all layers (what analyze does) it is read correctly
    pal = learn_palette(rects + [glass])
    p = layer_profile(classify(glass, pal), glass.x, glass.y, x0=30.0, S=55.0)
    tb = truth.boundaries
    t = tb[tb["photo"] == "layer_01.jpg"]
    return float(np.nanmax(np.abs(p["D"] - np.interp(p["y"], t["y_mm"], t["D"]))))


def test_a_layer_of_the_other_materials_colours(closed):
    """Bar: docs/test-tolerances.md row "excavation photos, the glass layer ..."."""
    assert other_colours_error(closed, check_refusal=True) < 0.0135  # was 0.03


def _cover(im, m, mid):
    """Paint over marker ``mid`` (of the truth's marker table ``m`` of one photo), 1.4x its size."""
    c = m[m["id"] == mid][["u_px", "v_px"]].to_numpy()
    ctr = c.mean(axis=0)
    poly = (ctr + 1.4 * (c - ctr)).astype(np.int32)
    cv2.fillPoly(im, [poly], (200, 200, 200))  # a finger / a grain heap on it


def hidden_marker_shift(closed):
    """Layer 3 of ``closed`` (render_closed) rectified with marker 1 covered: the markers
    found and the median |x_b - x_b with every marker| (mm).  Also used by
    benchmarks/bench_test_tolerances.py."""
    scene, field, photos, layers, truth = closed
    rig = truth.rig
    img = _decode(photos[2])
    tm = truth.markers
    m = tm[(tm["photo"] == layers["photo"][2])]
    one = img.copy()
    _cover(one, m, 1)
    r = rectify(one, rig, float(layers["z_mm"][2]), name="one_hidden.jpg")
    full = rectify(img, rig, float(layers["z_mm"][2]))
    cls = learn_palette([full])
    pa = layer_profile(classify(full, cls), full.x, full.y, x0=30.0, S=55.0)
    pb = layer_profile(classify(r, cls), r.x, r.y, x0=30.0, S=55.0)
    return r.markers_found, float(np.nanmedian(np.abs(pa["x_b"] - pb["x_b"])))


def test_hidden_marker(closed):
    """Bar: docs/test-tolerances.md row "excavation photos, a marker hidden ..."."""
    scene, field, photos, layers, truth = closed
    rig = truth.rig
    img = _decode(photos[2])
    tm = truth.markers
    m = tm[(tm["photo"] == layers["photo"][2])]
    markers_found, shift = hidden_marker_shift(closed)
    assert markers_found == (0, 2, 3, 4, 5)
    # the layer maps to the same place: compare where x_b lands
    assert shift < 0.0105  # was 0.05
    side = img.copy()
    for mid in (3, 4, 5):  # a whole rim hidden
        _cover(side, m, mid)
    with pytest.raises(ExcavationError, match=r"side.jpg: found markers \[0, 1, 2\] of \[0, 1, 2, 3, 4, 5\]"):
        rectify(side, rig, float(layers["z_mm"][2]), name="side.jpg")


def far_boundary_errors(seed=4):
    """open_y066's demo field photographed at z = 20 mm with a shear S = 100 mm, so large
    that the moved part's boundary lies beyond the view (120 mm), render seed ``seed``.
    Returns (profile, truth x_b at its rows, dict): ``beyond`` / ``ok`` the rows flagged
    beyond_right / ok, ``median`` and ``p90`` of the ok rows' |x_b error| (mm), ``big_off``
    the largest distance (mm) of a row with an error above 3 mm from the material interface
    y = 26.6 mm (0 if none).  Also used by benchmarks/bench_test_tolerances.py."""
    scene = load_scene("open_y066")
    field = demo_field(scene)
    rendered = render_layers(field, scene, seed=seed, z=[20.0], S=100.0, camera=SMALL)
    photos, truth = rendered.photos, rendered.truth
    r = rectify(_decode(photos[0]), truth.rig, 20.0, name="far.jpg")
    p = layer_profile(classify(r, learn_palette([r])), r.x, r.y, x0=30.0, S=100.0)
    t = truth.boundaries
    xt = np.interp(p["y"], t["y_mm"], t["x_b_mm"])
    ok = p["flag"] == "ok"
    err = np.abs(p.loc[ok, "x_b"] - xt[ok])
    big = p.loc[ok, "y"][err > 3.0]
    return p, xt, dict(beyond=int((p["flag"] == "beyond_right").sum()), ok=int(ok.sum()),
                       median=float(np.median(err)), p90=float(np.percentile(err, 90)),
                       big_off=float(np.abs(big - 26.6).max()) if len(big) else 0.0)


def test_boundary_leaves_the_photo():
    """Bars: docs/test-tolerances.md rows "excavation photo, boundary beyond the view ..."."""
    p, xt, e = far_boundary_errors(4)
    beyond = p["flag"] == "beyond_right"
    assert e["beyond"] > 77.1  # 4-sigma bound 77.07 (was 77; before that 50)
    assert (xt[beyond] > 118.0).all() and p.loc[beyond, "D"].isna().all()
    assert e["ok"] > 273  # was 100
    assert e["median"] < 0.3
    # where the boundary runs almost along the rows (dx_b/dy ~ 25 here: one grain in y
    # spans 10 mm in x) a row is read to about a mm
    assert e["p90"] < 0.99  # was 1.5
    # worse only in the row that straddles the material interface (y = 26.6 mm), whose
    # pixels mix four colours
    assert e["big_off"] < 0.3


def rotated_photo_errors(closed, back):
    """Layer 4 of ``closed`` (render_closed) against ``back``, the same photo read back
    from a JPEG stored rotated with its EXIF orientation (quality 95): ``marker_rms`` of the
    read-back photo's rectification (mm) and ``D_median`` the median |D - D of the
    original|.  Also used by benchmarks/bench_test_tolerances.py."""
    scene, field, photos, layers, truth = closed
    rig = truth.rig
    z = float(layers["z_mm"][3])
    a = rectify(_decode(photos[3]), rig, z)
    b = rectify(back, rig, z, name="rot.jpg")
    pal = learn_palette([a])
    pa = layer_profile(classify(a, pal), a.x, a.y, x0=30.0, S=55.0)
    pb = layer_profile(classify(b, pal), b.x, b.y, x0=30.0, S=55.0)
    return dict(marker_rms=float(b.marker_rms_mm), D_median=float(np.nanmedian(np.abs(pa["D"] - pb["D"]))))


def rotated_back(photo, tmp_path):
    """``photo`` (JPEG bytes) stored rotated with EXIF orientation 8 in ``tmp_path``/rot.jpg
    and read back with read_photo."""
    from PIL import Image

    im = Image.open(__import__("io").BytesIO(photo))
    ex = im.getexif()
    ex[0x0112] = 8  # "rotate 270 CW to display"
    im.transpose(Image.Transpose.ROTATE_270).save(tmp_path / "rot.jpg", exif=ex, quality=95)
    return read_photo(tmp_path / "rot.jpg")


def test_grey_scale_and_exif_rotated_photos(closed, tmp_path):
    """Bars: docs/test-tolerances.md rows "excavation photos, EXIF-rotated ..."."""
    scene, field, photos, layers, truth = closed
    rig = truth.rig
    img = _decode(photos[3])
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    cv2.imwrite(str(tmp_path / "grey.jpg"), grey)
    with pytest.raises(ExcavationError, match="grey.jpg: grey-scale photo"):
        read_photo(tmp_path / "grey.jpg")
    # the camera held upright: pixels stored rotated, EXIF says how to show them
    back = rotated_back(photos[3], tmp_path)
    assert back.shape == img.shape
    e = rotated_photo_errors(closed, back)
    assert e["marker_rms"] < 0.059  # was 0.1
    assert e["D_median"] < 0.0011  # was 0.003


def test_phone_camera_sizes():
    for mp in (8, 12, 24):
        w, h = Camera.phone(mp).image_size
        assert abs(w * h / 1e6 - mp) < 0.05 * mp and abs(w / h - 4 / 3) < 0.01
    ph = Camera.phone(12)
    assert ph.distortion[0] < -0.1 and ph.exposure[1] / ph.exposure[0] > 1.5 and ph.white_balance == (0.85, 1.15)
    with pytest.raises(ValueError, match="megapixels"):
        Camera.phone(0.1)


def render_phone_set(seed=21):
    """A phone's wide lens (1 MP to stay fast), EXIF tags as a phone held in turn portrait,
    upside down and portrait the other way, render seed ``seed``: (camera, rendering)."""
    scene = load_scene("closed_h10")
    cam = Camera.phone(1.0, orientations=(6, 3, 8))
    r = render_layers(demo_field(scene), scene, seed=seed, z=[30.0, 17.0, 4.0], S=55.0, camera=cam)
    return cam, r


@pytest.fixture(scope="module")
def phone_set():
    return render_phone_set(21)


def lens_errors(r, d, raw):
    """The phone set ``r`` (render_phone_set) written in ``d`` (its photos, layers.csv one
    level up), ``raw`` layer_01 in the sensor's frame: ``corner_max`` / ``corner_rms`` the
    detected marker corners against the true (distorted) ones (px), ``marker_max`` the
    rectification's largest marker error through the lens (mm) and ``pin_ratio`` that of a
    pinhole rig / it; the analysis with the true lens: ``marker_err`` and ``D_rms`` (the
    score's largest over the layers), ``warnings``, ``rim_edges``; as a pinhole: ``warnings0``,
    the lens check's ``marker_z``, ``rim_z``, ``rim_bow``, ``k1_extra`` and ``score_ratio``
    its marker error / the lens one's.  Also used by benchmarks/bench_test_tolerances.py."""
    from dataclasses import replace

    rig = r.truth.rig
    tm = r.truth.markers
    rr = rectify(raw, rig, 30.0, name="layer_01.jpg")
    m = tm[tm["photo"] == "layer_01.jpg"].sort_values(["id", "corner"])
    e = np.hypot(*(rr.corners_px - m[["u_px", "v_px"]].to_numpy()).T)
    pin = replace(rig, distortion=())
    out = dict(corner_max=float(e.max()), corner_rms=float(np.sqrt(np.mean(e ** 2))),
               marker_max=float(rr.marker_max_mm), pin_ratio=float(rectify(raw, pin, 30.0).marker_max_mm / rr.marker_max_mm))
    res = analyze(d, d.parent / "layers.csv", progress=False)
    s = score(res, r.truth)
    res0 = analyze(d, d.parent / "layers.csv", rig=pin, progress=False)
    s0 = score(res0, replace(r.truth, rig=pin))
    out.update(marker_err=float(s.marker_err_max_mm), D_rms=float(s.D_rms_max), warnings=len(res.warnings),
               rim_edges=res.lens.rim_edges, warnings0=len(res0.warnings), marker_z=res0.lens.marker_z,
               rim_z=res0.lens.rim_z, rim_bow=res0.lens.rim_bow_mm, k1_extra=res0.lens.k1_extra,
               score_ratio=float(s0.marker_err_max_mm / s.marker_err_max_mm))
    return res0, s, out


def test_lens_distortion_rendered_and_undistorted(phone_set, tmp_path):
    """Bars: docs/test-tolerances.md rows "phone lens ..."."""
    from PIL import Image

    cam, r = phone_set
    d = _write(tmp_path, r.photos, r.layers, r.truth)
    rig = r.truth.rig
    assert rig.distortion == tuple(cam.distortion)
    # the tags are written, the pixels stay the sensor's
    for i, o in enumerate((6, 3, 8)):
        with Image.open(d / r.layers["photo"][i]) as im:
            assert im.getexif().get(0x0112, 1) == o and im.size == cam.image_size
    assert read_photo(d / "layer_01.jpg").shape[:2] == cam.image_size  # shown upright: portrait
    raw = read_photo(d / "layer_01.jpg", sensor_frame=True)
    assert raw.shape[:2] == cam.image_size[::-1]
    # the true (distorted) marker corners are where the detector finds them, and the
    # rectification through the lens maps them onto the rim
    res0, s, e = lens_errors(r, d, raw)
    # ArUco corners on a 1 MP photo: a few tenths of a px (the lens moves them by tens of px)
    # Rows "phone lens ..." of docs/test-tolerances.md, measured over render seeds 0..29
    # (`bench_test_tolerances.py --only lens --seeds 30`): the bars set from seeds 0..9
    # (RMS 0.29, markers 0.076 mm) failed seeds 10..29 (up to 0.305 px, 0.086 mm: the
    # tails are heavier than ten seeds show), so the bars are the 30-seed 4-sigma bounds.
    # (seeds 0-29: RMS 0.223 +- 0.024 px, largest 0.334 +- 0.045; markers 0.060 +- 0.008 mm;
    # pinhole / lens 14.3 +- 1.9)
    assert e["corner_max"] < 0.49 and e["corner_rms"] < 0.318  # were 0.5, 0.25, 0.29
    assert e["marker_max"] < 0.0908  # was 0.1, 0.076
    assert e["pin_ratio"] > 6.82  # 4-sigma bound 6.818 (was 6.8; before that 2)
    # end to end with the true lens: within the tolerances, no warning
    # (seeds 0-29: 0.0164 +- 0.0035 mm, D RMS 0.0086 +- 0.0025, up to 0.0166; with seeds
    # 0-9 alone this seed's 0.0166 looked 4.2 sd out: the spread of ten seeds was small)
    assert e["marker_err"] < 0.027 and e["D_rms"] < 0.0186, s.per_layer  # were 0.1, 0.02, 0.0169
    assert e["warnings"] == 0 and e["rim_edges"] >= 4
    # the same photos analysed as a pinhole: the lens check warns and names the program
    assert e["warnings0"] == 1 and "calibrate_camera.py" in res0.warnings[0]
    assert e["marker_z"] > 6 and e["rim_z"] > 6 and e["rim_bow"] < 0  # barrel
    assert e["k1_extra"] < -0.16  # was -0.05 (seeds 0-9: -0.1654 +- 0.0014)
    assert e["score_ratio"] > 6.48  # 4-sigma bound 6.473 (was 6.4; before that 3)


def tagged_frames_marker_max(closed, tmp_path):
    """Layers 1 and 4 of ``closed`` (render_closed) written in ``tmp_path``/photos, the first
    as a phone stores it (sensor pixels, EXIF 6), the second rotated by software and tagged
    back (EXIF 8), and analysed: (photo folder, layer table, largest marker error in mm).
    Also used by benchmarks/bench_test_tolerances.py."""
    from PIL import Image

    scene, field, photos, layers, truth = closed
    sel = layers.iloc[[0, 3]].reset_index(drop=True)
    d = tmp_path / "photos"
    d.mkdir()
    for k, (i, mode) in enumerate(((0, "sensor"), (3, "software"))):
        im = Image.open(__import__("io").BytesIO(photos[i]))
        ex = im.getexif()
        if mode == "sensor":
            ex[0x0112] = 6
            im.save(d / sel["photo"][k], exif=ex, quality=95)
        else:
            ex[0x0112] = 8
            im.transpose(Image.Transpose.ROTATE_270).save(d / sel["photo"][k], exif=ex, quality=95)
    sel.to_csv(tmp_path / "layers.csv", index=False)
    save_rig(truth.rig, tmp_path / "rig.json")
    res = analyze(d, tmp_path / "layers.csv", progress=False)
    return d, sel, float(res.layers["marker_max_mm"].max())


def test_analyze_reads_the_frame_that_fits_the_calibration(closed, tmp_path):
    """A phone stores the sensor's pixels and a tag (read as taken); software that rotated
    the pixels and tagged them back is read as displayed; untagged rotated pixels are
    refused with the sizes named.  Bar: docs/test-tolerances.md row "excavation photos,
    EXIF-tagged ..."."""
    from PIL import Image

    scene, field, photos, layers, truth = closed
    d, sel, largest = tagged_frames_marker_max(closed, tmp_path)
    assert largest < 0.1
    Image.open(__import__("io").BytesIO(photos[0])).transpose(Image.Transpose.ROTATE_90).save(d / sel["photo"][0])
    with pytest.raises(ExcavationError, match=r"photo is 600x900 px but the camera was calibrated for 900x600"):
        analyze(d, tmp_path / "layers.csv", progress=False)
