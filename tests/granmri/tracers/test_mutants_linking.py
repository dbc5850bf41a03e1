"""Tests killing survivors of the mutation run of granmri/tracers/linking.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes."""

import numpy as np
import pandas as pd
import pytest

from granmri.tracers import link


def _lattice(step, n_frames=4):
    """Tracers on a 2 mm lattice (well apart), all displaced by ``step`` mm in x per frame."""
    yy, zz = np.meshgrid(np.arange(1.0, 20.0, 2.0), np.arange(0.5, 6.0, 2.0))
    x0 = np.random.default_rng(0).uniform(5, 35, yy.size)
    rows = [pd.DataFrame({"x": x0 + step * f, "y": yy.ravel(), "z": zz.ravel(), "frame": f})
            for f in range(n_frames)]
    return pd.concat(rows, ignore_index=True), yy.size


@pytest.mark.parametrize("step", [2.5, -2.5])
def test_every_tracer_one_track_either_direction(step):
    """Uniform motion of +-2.5 mm per frame (the step given): every tracer is linked
    into one track over the 4 frames, the particle ids are 0..n-1, and the table keeps
    its columns (plus particle, link_cost, dx_pred) and rows."""
    df, n = _lattice(step)
    tracks = link(df, step=step, search_range=0.7).tracks
    assert list(tracks.columns) == ["x", "y", "z", "frame", "particle", "link_cost", "dx_pred"]
    assert len(tracks) == len(df)
    assert sorted(tracks["particle"].unique()) == list(range(n))
    assert (tracks.groupby("particle").size() == 4).all()
    assert np.allclose(tracks.groupby("particle")["x"].apply(lambda v: np.diff(v.to_numpy()).mean()), step)


@pytest.mark.parametrize("bad", [None, np.nan, -1.0, 0.0])
def test_search_range_must_be_a_positive_distance(bad):
    df, _ = _lattice(2.5, 2)
    with pytest.raises(ValueError, match="search_range must be a positive distance"):
        link(df, step=2.5, search_range=bad)
