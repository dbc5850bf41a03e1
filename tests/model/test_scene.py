"""Scenes: loading, round trip, validation rules (one test per rule), physics helpers."""

import dataclasses
import math

import numpy as np
import pytest

from model import Scene, SceneError, list_scenes, load_scene

BASE = {
    "name": "t",
    "cell": "closed",
    "width": 45.0,
    "height": 40.0,
    "pressure": "hydrostatic",
    "load": 3.0,
    "materials": {
        "corundum": {"mu": 0.6544, "density": 2.0, "grain": 0.33, "a_over_d": 0.11},
        "glass": {"mu": 0.4020, "density": 1.5, "grain": 0.48, "a_over_d": 0.42},
    },
    "layers": [{"material": "corundum", "below": 10.0}, {"material": "glass"}],
}


def make(**kw):
    import copy

    d = copy.deepcopy(BASE)
    d.update(kw)
    return d


def test_shipped_scenes_load_and_round_trip():
    names = list_scenes()
    for want in ["closed_h05", "closed_h08", "closed_h10", "closed_h11", "closed_h125", "closed_h14",
                 "open_y030", "open_y066", "open_y094", "split_glass", "split_corundum",
                 "refraction_tilted", "gedanken_reflection"]:
        assert want in names
    for n in names:
        s = load_scene(n)
        assert Scene.from_dict(s.to_dict()) == s


def test_paper_geometry_of_shipped_scenes():
    s = load_scene("closed_h125")
    assert (s.width, s.height, s.load) == (45.0, 40.0, 3.0)
    assert s.material_names[s.material_index(10.0, 12.4)] == "corundum"
    assert s.material_names[s.material_index(10.0, 12.5)] == "glass"
    o = load_scene("open_y094")
    assert (o.width, o.height, o.split, o.load) == (40.0, 34.0, 20.0, 0.0)
    assert o.material_names[o.material_index(29.3, 5.0)] == "corundum"
    assert o.material_names[o.material_index(29.4, 5.0)] == "glass"


def test_hydrostatic_pressure_values():
    s = Scene.from_dict(BASE)
    # mean column weight: 10 mm of corundum (2.0) + 30 mm of glass (1.5) = 65; load 3 -> 195
    assert s.top_pressure == pytest.approx(195.0)
    assert s.pressure_at(5.0, 40.0) == pytest.approx(195.0)
    assert s.pressure_at(5.0, 10.0) == pytest.approx(195.0 + 45.0)
    assert s.pressure_at(5.0, 0.0) == pytest.approx(195.0 + 65.0)
    o = load_scene("open_y066").replace(pressure="hydrostatic")   # per column
    assert o.pressure_at(10.0, 34.0) == 0.0  # free surface
    assert o.pressure_at(10.0, 0.0) == pytest.approx(2.0 * 34)
    assert o.pressure_at(30.0, 0.0) == pytest.approx(1.5 * 34)


def test_open_paper_scenes_use_the_equilibrated_pressure():
    """The paper's y_c assumes one pressure growing linearly with depth: the shipped open
    cells say ``equilibrated``; the pressure is the mean density (26.6 mm of corundum at
    2.0, 13.4 mm of glass at 1.5 across 40 mm) times the depth, the same on both sides
    of the interface (catches a per-column pressure that jumps by 2.0/1.5 there)."""
    o = load_scene("open_y066")
    assert o.pressure == "equilibrated"
    rho = (26.6 * 2.0 + 13.4 * 1.5) / 40.0
    y = np.array([1.0, 26.5, 26.7, 39.0])
    for z in (0.0, 10.0, 33.0):
        assert np.allclose(o.pressure_at(y, np.full(4, z)), rho * (34.0 - z), rtol=1e-12)
    assert o.row_density(np.array([0.0, 17.0]))[1] == pytest.approx(rho, rel=1e-12)


def test_equilibrated_agrees_with_per_column_for_horizontal_layers():
    """closed cells (horizontal layers): the two hydrostatic forms give the same numbers."""
    s = Scene.from_dict(BASE)
    e = s.replace(pressure="equilibrated")
    rng = np.random.default_rng(4)
    y, z = rng.uniform(0, 45, 300), rng.uniform(0, 40, 300)
    assert np.array_equal(s.pressure_at(y, z), e.pressure_at(y, z))


def test_equilibrated_tilted_interface_is_the_mean_density_integral():
    """refraction_tilted's interface runs from (0, 10) to (45, 30): the corundum fraction
    of a row at height z is 1 below 10, (30 - z)/20 between, 0 above.  The pressure at
    the bottom is the integral of the row density (exact: 10 mm of corundum, 20 mm
    with the fraction falling linearly, 10 mm of glass); a midpoint or per-column slip
    changes it by more than the 1e-9 asked."""
    t = load_scene("refraction_tilted").replace(pressure="equilibrated")
    rc, rg = t.material("corundum").density, t.material("glass").density
    H = t.height
    want = 10 * rc + 20 * 0.5 * (rc + rg) + (H - 30) * rg
    assert t.pressure_at(np.array([1.0, 44.0]), np.zeros(2)) == pytest.approx([want, want], rel=1e-9)
    assert t.row_density(np.array([20.0]))[0] == pytest.approx(0.5 * (rc + rg), rel=1e-12)


def test_janssen_screening_closed_form():
    """With Janssen screening dp/ds = rho - p/lambda (s the depth): one material, no load,
    p = rho lambda (1 - exp(-s/lambda)), lambda = W / (2 K mu_w); with a top load p0 it
    adds p0 exp(-s/lambda).  Checked for the per-column and the equilibrated form and for
    layers (each layer's weight screened from its own height)."""
    d = make(materials={"a": {"mu": 0.5, "density": 1.5}}, layers=[{"material": "a"}], load=0.0,
             janssen={"k": 0.5, "wall_friction": 0.4})
    s = Scene.from_dict(d)
    lam = 45.0 / (2 * 0.5 * 0.4)
    assert s.screening_length == pytest.approx(lam)
    z = np.array([0.0, 13.0, 40.0])
    want = 1.5 * lam * (1 - np.exp(-(40.0 - z) / lam))
    assert s.pressure_at(np.full(3, 7.0), z) == pytest.approx(want, rel=1e-9)
    assert s.replace(pressure="equilibrated").pressure_at(np.full(3, 7.0), z) == pytest.approx(want, rel=1e-9)
    s2 = Scene.from_dict({**BASE, "janssen": {"k": 0.5, "wall_friction": 0.4}})
    p0 = s2.top_pressure
    # z = 0: glass 30 mm on top screened, corundum 10 mm below; load decays over 40 mm
    e = lambda s_: np.exp(-s_ / lam)  # noqa: E731
    want0 = p0 * e(40) + 1.5 * lam * (e(10) - e(40)) + 2.0 * lam * (1 - e(10))
    assert s2.pressure_at(3.0, 0.0) == pytest.approx(want0, rel=1e-9)
    o = load_scene("open_y066").replace(pressure="hydrostatic", janssen={"k": 0.5, "wall_friction": 0.4})
    lam_o = 40.0 / (2 * 0.5 * 0.4)
    assert o.pressure_at(np.array([10.0, 30.0]), np.zeros(2)) == pytest.approx(
        np.array([2.0, 1.5]) * lam_o * (1 - np.exp(-34.0 / lam_o)), rel=1e-9)


@pytest.mark.parametrize("change, key", [
    (dict(pressure="lithostatic"), "pressure"),
    (dict(janssen={"k": 0.5}), "janssen.wall_friction"),
    (dict(janssen={"k": 0.5, "wall_friction": 0.3, "x": 1}), "janssen.x"),
    (dict(janssen={"k": -0.5, "wall_friction": 0.3}), "janssen.k"),
    (dict(pressure="uniform", janssen={"k": 0.5, "wall_friction": 0.3}), "janssen"),
])
def test_pressure_model_errors_named(change, key):
    with pytest.raises(SceneError, match=key):
        Scene.from_dict(make(**change))


def test_uncalibrated_material_refused_by_the_mesh_naming_the_keys():
    """No silent 0.5 mm / 0.4: a material without grain or a_over_d loads (the narrow band
    does not need them) but its lattice constant is an error naming both keys."""
    s = Scene.from_dict(make(materials={"corundum": {"mu": 0.6544, "grain": 0.33},
                                        "glass": {"mu": 0.4020}}))
    assert s.material("glass").grain is None and "grain" not in s.to_dict()["materials"]["glass"]
    with pytest.raises(SceneError, match=r"materials.glass.grain.*materials.glass.a_over_d"):
        s.material("glass").a
    with pytest.raises(SceneError, match=r"materials.corundum.a_over_d"):
        s.a_values


def test_general_column_weight_matches_fast_paths():
    rng = np.random.default_rng(1)
    y, z = rng.uniform(0, 45, 200), rng.uniform(0, 40, 200)
    s = Scene.from_dict(BASE)  # horizontal interface: the z-only fast path
    assert np.allclose(s.pressure_at(y, z), s.top_pressure + s.column_weight(y, z))
    o = load_scene("open_y066").replace(pressure="hydrostatic")  # vertical interface: the per-column fast path
    y, z = rng.uniform(0, 40, 200), rng.uniform(0, 34, 200)
    assert np.allclose(o.pressure_at(y, z), o.top_pressure + o.column_weight(y, z))


def test_segment_strength_exact_split_at_interface():
    s = Scene.from_dict(make(pressure="uniform", load=0.0))
    # vertical segment from z=5 to z=15 crosses the interface at 10: 5 mm of each
    v = s.segment_strength([[3.0, 5.0]], [[3.0, 15.0]])[0]
    assert v == pytest.approx(5 * 0.6544 + 5 * 0.4020, rel=1e-12)
    h = Scene.from_dict(BASE)
    # hydrostatic: integral of mu * p, p linear in z in each layer
    v = h.segment_strength([[3.0, 5.0]], [[3.0, 15.0]])[0]
    p = lambda z: h.pressure_at(3.0, z)  # noqa: E731
    want = 0.6544 * 5 * p(7.5) + 0.4020 * 5 * p(12.5)
    assert v == pytest.approx(want, rel=1e-12)


def test_polygon_layer():
    s = load_scene("refraction_tilted")
    assert s.material_names[s.material_index(40.0, 5.0)] == "corundum"
    assert s.material_names[s.material_index(5.0, 30.0)] == "glass"


@pytest.mark.parametrize(
    "change, key",
    [
        (dict(colour=1), "colour"),
        (dict(materials={"corundum": {"mu": 0.6, "hardness": 3}}, layers=[{"material": "corundum"}]), "hardness"),
        (dict(layers=[{"material": "corundum", "below": 10.0, "thickness": 2}, {"material": "glass"}]), "thickness"),
        (dict(band={"start": [0, 0], "middle": [1, 1]}), "band.middle"),
    ],
)
def test_unknown_keys_named(change, key):
    with pytest.raises(SceneError, match=key):
        Scene.from_dict(make(**change))


def test_missing_materials_named():
    d = make()
    del d["materials"]
    with pytest.raises(SceneError, match="materials"):
        Scene.from_dict(d)
    with pytest.raises(SceneError, match="materials"):
        Scene.from_dict(make(materials={}))


def test_layer_with_undefined_material_named():
    with pytest.raises(SceneError, match=r"layers\[1\].material.*sand"):
        Scene.from_dict(make(layers=[{"material": "corundum", "below": 5.0}, {"material": "sand"}]))


@pytest.mark.parametrize("mu", [0.0, -0.3])
def test_nonpositive_mu_named(mu):
    d = make()
    d["materials"]["glass"]["mu"] = mu
    with pytest.raises(SceneError, match="materials.glass.mu"):
        Scene.from_dict(d)


@pytest.mark.parametrize("key", ["width", "load"])
def test_nonfinite_numbers_named(key):
    with pytest.raises(SceneError, match=key):
        Scene.from_dict(make(**{key: math.nan}))
    with pytest.raises(SceneError, match=key):
        Scene.from_dict(make(**{key: math.inf}))


def test_nonfinite_material_number_named():
    d = make()
    d["materials"]["corundum"]["density"] = math.nan
    with pytest.raises(SceneError, match="materials.corundum.density"):
        Scene.from_dict(d)


def test_negative_load_named():
    with pytest.raises(SceneError, match="load"):
        Scene.from_dict(make(load=-1.0))


def test_split_outside_cell_named():
    with pytest.raises(SceneError, match="split"):
        Scene.from_dict(make(cell="open", split=50.0))
    with pytest.raises(SceneError, match="split"):
        Scene.from_dict(make(cell="open", split=0.0))


def test_band_end_outside_or_inside_cell_named():
    with pytest.raises(SceneError, match="band.start"):
        Scene.from_dict(make(band={"start": [-1.0, 0.0]}))
    with pytest.raises(SceneError, match="band.end"):
        Scene.from_dict(make(band={"end": [20.0, 20.0]}))  # interior, not on the boundary


def test_self_intersecting_polygon_named():
    bow = [[0, 0], [10, 10], [10, 0], [0, 10]]
    with pytest.raises(SceneError, match=r"layers\[0\].polygon.*self-intersects"):
        Scene.from_dict(make(layers=[{"material": "corundum", "polygon": bow}, {"material": "glass"}]))


def test_point_without_layer_named():
    with pytest.raises(SceneError, match="belongs to no layer"):
        Scene.from_dict(make(layers=[{"material": "corundum", "below": 10.0}]))


def test_load_scene_file_errors_name_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\ncell = 'closed'\nwidth = 45\nheight = 40\nwobble = 1\n"
                   "[materials.a]\nmu = 0.5\n[[layers]]\nmaterial = 'a'\n")
    with pytest.raises(SceneError, match=r"bad.toml.*wobble"):
        load_scene(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("name = \n")
    with pytest.raises(SceneError, match="broken.toml.*TOML"):
        load_scene(broken)
    nanfile = tmp_path / "nan.toml"
    nanfile.write_text("name = 'x'\ncell = 'closed'\nwidth = nan\nheight = 40\n"
                       "[materials.a]\nmu = 0.5\n[[layers]]\nmaterial = 'a'\n")
    with pytest.raises(SceneError, match=r"nan.toml.*width"):
        load_scene(nanfile)
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        load_scene(tmp_path / "nope.toml")


def test_scene_is_frozen():
    s = Scene.from_dict(BASE)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.width = 3.0


def _two_layers(**first):
    return {"name": "t", "cell": "closed", "width": 45.0, "height": 40.0, "pressure": "uniform", "load": 0.0,
            "materials": {"a": {"mu": 0.6, "density": 2.0, "grain": 0.3, "a_over_d": 0.1},
                          "b": {"mu": 0.4, "density": 1.5, "grain": 0.5, "a_over_d": 0.4}},
            "layers": [{"material": "a", **first}, {"material": "b"}]}


@pytest.mark.parametrize("first, msg", [
    ({"below": 50.0}, r"'layers\[0\].below' = 50 lies outside the cell \(z 0..40 mm\)"),
    ({"left_of": -1.0}, r"'layers\[0\].left_of' = -1 lies outside the cell"),
    ({"polygon": [[50, 1], [60, 1], [55, 9]]}, r"'layers\[0\]' \(material 'a'\) covers no part of the cell.*select no"),
])
def test_layer_covering_no_part_of_the_cell_is_refused(first, msg):
    """A layer outside the cell used to be accepted and silently unused (issue 16)."""
    with pytest.raises(SceneError, match=msg):
        Scene.from_dict(_two_layers(**first))


def test_layer_shadowed_by_earlier_layers_is_refused():
    d = _two_layers(below=20.0)
    d["layers"].append({"material": "a", "below": 5.0})  # after a layer that fills the rest
    with pytest.raises(SceneError, match=r"'layers\[2\]'.*taken by the layers before it"):
        Scene.from_dict(d)


def test_thin_layer_and_interface_on_the_boundary_are_accepted():
    assert Scene.from_dict(_two_layers(below=0.03)).material_index(10.0, 0.01) == 0  # thinner than any grid
    assert Scene.from_dict(_two_layers(below=0.0)).material_index(10.0, 0.0) == 1  # interface at the bottom
    assert Scene.from_dict(_two_layers(below=40.0)).material_index(10.0, 39.9) == 0  # ... at the top
