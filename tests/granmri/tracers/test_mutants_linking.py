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


def _pairs(tracks):
    """{(x, y) of the frame-0 tracer: (x, y) of the frame-1 tracer} of the links."""
    t = tracks[tracks["particle"] >= 0].sort_values(["particle", "frame"])
    out = {}
    for _, g in t.groupby("particle"):
        a, b = g.iloc[0], g.iloc[1]
        out[(round(a["x"], 6), round(a["y"], 6))] = (round(b["x"], 6), round(b["y"], 6))
    return out


def test_exactly_predicted_motion_links_every_tracer_whatever_the_row_order():
    """Motion predicted exactly (distance 0 to the prediction) with the second frame's
    rows in reverse order: each tracer still links to its own partner (the
    de-duplication key of the zero-distance candidates must tell every (a, b) pair
    apart, not only pairs with a different a + b)."""
    df, n = _lattice(2.5, 2)
    f1 = df[df["frame"] == 1].iloc[::-1]
    df = pd.concat([df[df["frame"] == 0], f1], ignore_index=True)
    tracks = link(df, predict=lambda y, z: np.full(np.shape(y), 2.5), search_range=0.7).tracks
    assert (tracks["particle"] >= 0).all()
    pairs = _pairs(tracks)
    assert len(pairs) == n
    assert all(b == (round(a[0] + 2.5, 6), a[1]) for a, b in pairs.items())
    assert np.allclose(tracks.loc[tracks["frame"] == 1, "link_cost"], 0.0, atol=1e-20)


def _crowded():
    """Four ambiguous groups 10 mm apart in y (no displacement, search range 0.7 mm):
    three of two tracers A0 = (0, 0), A1 = (1, 0) per frame-0 side and B0 = (0.65, 0),
    B1 = (1.3, 0) in frame 1, whose best assignment is A0-B0 (0.65 mm, cost 0.4225) +
    A1-B1 (0.09): 0.5125 mm^2, against A1-B0 with A0 and B1 left unlinked, 0.1225 +
    2 x 0.245 = 0.6125; and one of A0 = (0, 0), A1 = (0.2, 0) and one B0 = (0.12, 0),
    which takes A1 (cost 0.0064 < 0.0144) and leaves A0 rejected."""
    rows, want = [], {}
    for g in range(3):
        y = 10.0 * g
        a = [(0.0, y), (1.0, y)]
        b = [(0.65, y), (1.3, y)]
        rows += [dict(x=x, y=yy, frame=0) for x, yy in a] + [dict(x=x, y=yy, frame=1) for x, yy in b]
        want[a[0]], want[a[1]] = b[0], b[1]
    y = 30.0
    rows += [dict(x=0.0, y=y, frame=0), dict(x=0.2, y=y, frame=0), dict(x=0.12, y=y, frame=1)]
    want[(0.2, y)] = (0.12, y)
    return pd.DataFrame(rows), want


@pytest.fixture(scope="module")
def crowded_result():
    df, want = _crowded()
    return link(df, predict=None, search_range=0.7), want


def test_crowded_groups_take_their_minimum_cost_assignment(crowded_result):
    """Each ambiguous group is assigned on its own, optimally, with leaving a tracer
    unlinked costing search_range^2 / 2: a link of 0.65 mm (inside the 0.7 mm range) is
    taken because it beats leaving two tracers unlinked (0.4225 < 0.49 mm^2)."""
    res, want = crowded_result
    assert _pairs(res.tracks) == want


def test_crowded_groups_report_their_costs_and_rejections(crowded_result):
    """link_cost is the squared distance of the link that reached the tracer; the
    report counts the one tracer with a candidate left unlinked and the 8 tracers of
    ambiguous groups."""
    res, _ = crowded_result
    t = res.tracks
    b = t[(t["frame"] == 1)].set_index("x")["link_cost"]
    assert np.allclose(b.loc[[0.65, 1.3, 0.12]].to_numpy(), [0.65 ** 2] * 3 + [0.09] * 3 + [0.08 ** 2], rtol=1e-9)
    row = res.report.pairs.iloc[0]
    assert (row["linked"], row["rejected"], row["ambiguous"]) == (7, 1, 8)


def test_default_table_cells_in_z_are_1_6_mm():
    """The report's table (and the vote) use bin_z = 1.6 mm by default: tracer heights
    0.5 ... 4.5 mm (a 4 mm span) make ceil(4 / 1.6) = 3 equal cells of 4/3 mm."""
    df, _ = _lattice(2.5, 2)
    table = link(df, step=2.5, search_range=0.7).report.table
    assert np.allclose(np.diff(np.unique(table["z"])), 4.0 / 3.0)


def _with_decoys(step, d_decoy, dy=(), dz=()):
    """The lattice moved by ``step`` in x between two frames, and for each tracer decoys
    in frame 1 displaced by ``d_decoy`` in x and by each of ``dy`` in y (or ``dz`` in z)."""
    df, n = _lattice(step, 2)
    f0 = df[df["frame"] == 0]
    dec = [f0.assign(x=f0["x"] + d_decoy, y=f0["y"] + v, frame=1) for v in dy]
    dec += [f0.assign(x=f0["x"] + d_decoy, z=f0["z"] + v, frame=1) for v in dz]
    return pd.concat([df] + dec, ignore_index=True), n


def _linked_by_step(tracks, step, n):
    """Every frame-0 tracer is linked to its own moved partner (dx = step, same y, z)."""
    t = tracks[tracks["particle"] >= 0].sort_values(["particle", "frame"])
    g = t.groupby("particle")
    dx = g["x"].apply(lambda v: np.diff(v.to_numpy())[0])
    dy = g["y"].apply(lambda v: np.diff(v.to_numpy())[0])
    return len(dx) == n and np.allclose(dx, step) and np.allclose(dy, 0.0)


@pytest.mark.parametrize("step, d_decoy", [(2.5, -2.0), (-2.5, -5.0)])
def test_vote_range_follows_the_step(step, d_decoy):
    """The vote considers displacements in (-0.3, 1.3) x step (mirrored for a negative
    step): two decoys per tracer at -2.0 mm for +2.5 mm steps (or -5.0 for -2.5) lie
    outside it and do not outvote the one true partner."""
    df, n = _with_decoys(step, d_decoy, dy=(-0.1, 0.1))
    assert _linked_by_step(link(df, step=step, search_range=0.7).tracks, step, n)


def test_vote_radius_in_y_is_the_first():
    """vote_radius = (0.3, 0.5) mm is (|dy|, |dz|): four decoys per tracer at 1.5 mm
    and |dy| 0.35-0.4 mm (outside 0.3) do not outvote the true partner at 2.5 mm."""
    df, n = _with_decoys(2.5, 1.5, dy=(-0.4, -0.35, 0.35, 0.4))
    assert _linked_by_step(link(df, step=2.5, search_range=0.7).tracks, 2.5, n)


def test_vote_radius_in_z_is_the_second():
    """Tracers that move 2.5 mm in x and 0.4 mm in z between scans (heights are less
    precise) vote within |dz| < 0.5 mm and are all linked; with 0.3 mm there would be no
    vote and no prediction."""
    df, n = _lattice(2.5, 2)
    df.loc[df["frame"] == 1, "z"] += 0.4
    t = link(df, step=2.5, search_range=0.7).tracks
    t = t[t["particle"] >= 0].sort_values(["particle", "frame"])
    assert t["particle"].nunique() == n
    assert np.allclose(t.groupby("particle")["x"].apply(lambda v: np.diff(v.to_numpy())[0]), 2.5)
