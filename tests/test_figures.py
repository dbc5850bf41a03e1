"""Every figure the programs write, checked by granmri.report.figure_problems: no
overlapping text, colour bars no taller than their maps, a unit on every axis.

Each figure is made by the library function the program calls, on small inputs; the
check runs as the figure is saved (tests/figures.py)."""


import numpy as np
import pytest
from scipy.special import erf

from granmri.fields import make_field
from model import load_scene
from tests.figures import checked_figures
from tests.pipelines.programs import ROOT


def assert_clean(found, expected):
    assert set(expected) <= set(found), f"figures not written: {set(expected) - set(found)}"
    bad = {k: v for k, v in found.items() if v}
    assert not bad, "\n".join(f"{k}: {p}" for k, v in bad.items() for p in v[:5])


def toy_field(scene):
    y = np.linspace(0, scene.width, 81)
    z = np.linspace(0, scene.height, 35)
    Y, Z = np.meshgrid(y, z)
    return make_field(y, z, 0.5 * (1 + erf((Y - (20 + 0.3 * Z)) / 1.5)), source="toy", scene=scene)


def test_mri_analysis_and_comparison_figures(tmp_path, monkeypatch):
    from data_synthetic.mri import make_dataset
    from granmri.compare import write_comparison
    from granmri.io import read_series
    from granmri.mri import analyze
    from granmri.report import save_mri_analysis

    scene = load_scene("open_y066")
    f = toy_field(scene)
    with checked_figures(monkeypatch) as found:
        make_dataset(f, scene, tmp_path / "ds", n_scans=2, z_range=(6.0, 22.0), fov_x=12.0, seed=3,
                     npz_dtype="uint16")
        res = analyze(read_series(tmp_path / "ds"), scene=scene, min_count=1)
        s = save_mri_analysis(res, tmp_path / "mri", scene=scene)
        write_comparison(res.field, f, tmp_path / "cmp", scene=scene, analysis_summary=s, dataset="ds",
                         title="ds: measured vs the model field it was rendered from")
    assert_clean(found, ["preview.png", "field.png", "profiles.png", "slice_tracks.png", "subpixel.png",
                         "comparison.png", "summary.png"])


def test_excavation_figures(tmp_path, monkeypatch):
    from data_synthetic.excavation import Camera, demo_field, make_dataset
    from granmri.excavation import analyze
    from granmri.report import save_excavation

    scene = load_scene("closed_h10")
    with checked_figures(monkeypatch) as found:
        make_dataset(demo_field(scene), scene, tmp_path / "ds", seed=7, n_layers=6,
                     camera=Camera(image_size=(480, 320)))
        r = analyze(tmp_path / "ds" / "photos", tmp_path / "ds" / "layers.csv")
        save_excavation(r, tmp_path / "exc")
    assert_clean(found, ["montage.png", "field.png", "profiles.png"])


def test_model_figures(tmp_path, monkeypatch):
    from model.narrow_band import narrow_band
    from model.report import ensemble_report, narrow_band_report, paper_bands, plot_fit_band

    sc = load_scene("open_y066")
    with checked_figures(monkeypatch) as found:
        narrow_band_report(sc, tmp_path / "nb", resolution=1.0)
        paper_bands(tmp_path / "paper.png", names=("closed_h10", "open_y066", "refraction_tilted"), resolution=1.0)
        ensemble_report(load_scene("closed_h10"), tmp_path / "mc", 4, scale=6)
        plot_fit_band(toy_field(sc), sc, narrow_band(sc, 1.0), toy_field(sc), tmp_path / "fit_band.png")
    assert_clean(found, ["band.png", "paper.png", "ensemble.png", "bands.png", "fit_band.png"])


def test_checker_finds_what_it_must():
    """The checker itself: overlapping titles, a colour bar taller than its map, an axis
    without a unit are each reported (a checker that passes everything catches nothing)."""
    import matplotlib.pyplot as plt

    from granmri.report import figure_problems

    fig, ax = plt.subplots(figsize=(4, 3))
    ax.set_xlabel("y (mm)")
    ax.set_ylabel("D")
    ax.text(0.5, 0.5, "one label", transform=ax.transAxes)
    ax.text(0.52, 0.5, "one label", transform=ax.transAxes)
    im = ax.imshow(np.zeros((2, 10)))
    fig.colorbar(im, ax=ax, label="D (slider = 1)")
    probs = figure_problems(fig)
    plt.close(fig)
    assert any("overlaps" in p for p in probs)
    assert any(p.startswith("colour bar") and "tall" in p for p in probs)
    assert any("y label 'D' names no unit" in p for p in probs)
    assert not any("x label" in p for p in probs)
    # an inset colour bar (a child axes, as plot_field makes) is checked too: its label is too long
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.set_xlabel("y (mm)")
    ax.set_ylabel("z (mm)")
    im = ax.imshow(np.zeros((2, 10)))
    fig.colorbar(im, cax=ax.inset_axes([1.03, 0, 0.04, 1]), label="a label far longer than the bar (mm)")
    probs = figure_problems(fig)
    plt.close(fig)
    assert len(probs) == 1 and "runs past its bar" in probs[0]


def test_field_colour_bar_marks_values_beyond_its_range():
    """The band-density bar stopped at its 99th percentile with no arrow while the data
    reached 1.0; plot_field now sets extend from the data."""
    import matplotlib.pyplot as plt

    from granmri.fields import plot_field

    sc = load_scene("open_y066")
    f = toy_field(sc)
    ax = plot_field(f, var="D", vmin=0, vmax=0.5)
    cb = ax.child_axes[0]._colorbar
    assert cb.extend == "max"
    plt.close(ax.figure)
    ax = plot_field(f)
    assert ax.child_axes[0]._colorbar.extend == "neither"
    plt.close(ax.figure)
