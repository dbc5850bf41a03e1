"""Linking across scans (granmri.tracers.link) against synthetic tracks of known truth."""

import numpy as np
import pandas as pd
import pytest
from scipy.special import erf

from data_synthetic.mri import place_tracers
from granmri.tracers import link


def _tracks_truth(seed, *, n_frames=6, step=2.5, D=None, L=40.0, W=40.0, H=6.0, jitter=0.02,
                  loc_err=(0.02, 0.02, 0.08), skip=()):
    """Tracer positions (no images) moving by D(y, z) * step, seen in 0 <= x < L."""
    rng = np.random.default_rng(seed)
    if D is None:
        D = lambda y, z: 0.5 * (1 + erf((y - (20 + 0.5 * z)) / 1.5))  # noqa: E731
    travel = step * n_frames
    P = place_tracers(int((L + travel + 4) * W * H / 8), [-travel - 2, 0.4, 0.4], [L + 2, W - 0.4, H - 0.4],
                      0.85, rng)
    rows = []
    for f in range(n_frames):
        vis = (P[:, 0] >= 0) & (P[:, 0] < L)
        if f not in skip:
            q = P[vis] + rng.normal(0, loc_err, (int(vis.sum()), 3))
            rows.append(pd.DataFrame(dict(x=q[:, 0], y=q[:, 1], z=q[:, 2], frame=f, truth=np.nonzero(vis)[0])))
        P[:, 0] += D(P[:, 1], P[:, 2]) * step
        P += rng.normal(0, jitter, P.shape)
    return pd.concat(rows, ignore_index=True)


def _link_errors(out):
    o = out[out["particle"] >= 0].sort_values(["particle", "frame"])
    same = o["particle"].to_numpy()[1:] == o["particle"].to_numpy()[:-1]
    t = o["truth"].to_numpy()
    wrong = (t[1:] != t[:-1])[same]
    # links that should exist: the same truth id in successive present frames
    tt = out.sort_values(["truth", "frame"])
    frames = np.unique(out["frame"])
    nxt = {a: b for a, b in zip(frames[:-1], frames[1:])}
    tf = tt["frame"].to_numpy()
    tid = tt["truth"].to_numpy()
    possible = ((tid[1:] == tid[:-1]) & (np.array([nxt.get(f, -1) for f in tf[:-1]]) == tf[1:])).sum()
    return int(same.sum()), int(wrong.sum()), int(possible)


@pytest.fixture(scope="module")
def paper_density_tracks():
    return _tracks_truth(7)


def paper_density_links(tr):
    """Linking the paper-density tracks ``tr`` (_tracks_truth): wrong / made links, made /
    possible, the prediction table's largest |dx| on the fixed side and |dx - 2.5| on the
    moving side (mm), and the wrong share of plain nearest-neighbour links of frames 0-1."""
    res = link(tr.drop(columns="truth"), step=2.5)
    out, rep = res.tracks, res.report
    out["truth"] = tr["truth"].to_numpy()
    n, wrong, possible = _link_errors(out)
    t = rep.table
    two = tr[tr["frame"] < 2]
    nn = link(two.drop(columns="truth"), predict=None, step=2.5, search_range=2.0).tracks
    nn["truth"] = two["truth"].to_numpy()
    n_nn, wrong_nn, _ = _link_errors(nn)
    return dict(wrong=wrong / n, made=n / possible, possible=possible, dx_fixed=float(t.loc[(t.y < 12) & (t.n > 5), "dx"].abs().max()),
                dx_moving=float((t.loc[(t.y > 30) & (t.n > 5), "dx"] - 2.5).abs().max()), nn_wrong=wrong_nn / n_nn)


def test_link_paper_density_16px_steps(paper_density_tracks):
    """docs/test-tolerances.md rows "linking at paper density ..." (track seeds 0..9)."""
    e = paper_density_links(paper_density_tracks)
    assert e["wrong"] <= 0.01, e
    # and every true link is made: none missed of 10 x ~5750 over seeds 0..9, a miss rate
    # below 5.2e-5 (95 %); the bar allows 3 misses, the 4th fails (p 0.0003 at that rate;
    # was 0.98, tolC)
    assert e["made"] >= 0.9994, e
    # the prediction recovers the field: moving side ~2.5 mm, fixed side ~0
    # (0.024 +- 0.004 and 0.028 +- 0.006 over seeds 0..9, bars mean + 4 sd; they were 0.1,
    # then 0.04 and 0.053 against bounds 0.0399 and 0.05264, tolC)
    assert e["dx_fixed"] < 0.0399 and e["dx_moving"] < 0.0526, e
    # plain nearest neighbour (no prediction) fails at this density: why we predict
    assert e["nn_wrong"] > 0.05, e


def test_link_leaving_and_entering_tracers_never_linked_to_strangers(paper_density_tracks):
    """Rows "linking, leaving and entering ..." of docs/test-tolerances.md."""
    e = stranger_links(paper_density_tracks)
    assert e["from_left"] == 0 and e["to_entered"] == 0
    # there were tracers leaving and entering in the moving part
    assert e["entered"] > ENTERED_BAR


ENTERED_BAR = 141  # 4-sigma bound over track seeds 0-9: 175.6 +- 8.8, 140.4 (was 100, then 140)


def stranger_links(tr):
    """Linking the paper-density tracks ``tr`` (_tracks_truth): dict of from_left (links
    from a tracer that has left the view), to_entered (links to a tracer just entered) and
    entered (tracers first seen after the first scan).  Also used by
    benchmarks/bench_test_tolerances.py."""
    out = link(tr.drop(columns="truth"), step=2.5).tracks
    out["truth"] = tr["truth"].to_numpy()
    present = set(zip(tr["truth"], tr["frame"]))
    o = out[out["particle"] >= 0].sort_values(["particle", "frame"])
    a, b = o.iloc[:-1], o.iloc[1:]
    same = a["particle"].to_numpy() == b["particle"].to_numpy()
    a, b = a[same], b[same]
    leaving = np.array([(t, f + 1) not in present for t, f in zip(a["truth"], a["frame"])])
    entering = np.array([(t, f - 1) not in present for t, f in zip(b["truth"], b["frame"])])
    return dict(from_left=int(leaving.sum()), to_entered=int(entering.sum()),
                entered=int((out.groupby("truth")["frame"].min() > 0).sum()))


def gap_and_still_links(seed_gap, seed_still):
    """(wrong / made, made / possible) of tracks with scan 3 missing (seed ``seed_gap``) and of
    tracks without motion (seed ``seed_still``)."""
    out = []
    for tr in (_tracks_truth(seed_gap, n_frames=6, skip=(3,)),
               _tracks_truth(seed_still, n_frames=4, D=lambda y, z: np.zeros_like(y))):
        lk = link(tr.drop(columns="truth"), step=2.5).tracks
        lk["truth"] = tr["truth"].to_numpy()
        n, wrong, possible = _link_errors(lk)
        out.append((wrong / n, n / possible))
    return out


GAP_SEED = 8  # the track seeds of the test below: GAP_SEED (a scan missing), GAP_SEED + 10 (no motion)


def test_link_missing_scan_and_no_moving_tracers():
    """docs/test-tolerances.md rows "linking, a scan missing ..." and "linking, no motion ..."."""
    (gw, gm), (sw, sm) = gap_and_still_links(GAP_SEED, GAP_SEED + 10)
    # made / possible: 0.99994 +- 0.0001 with a scan missing (bound 0.9995), 1 on every seed
    # without motion (none missed of 10 x ~3590; the bar allows 3 misses); were 0.97 and 0.98 (tolC)
    assert gw <= 0.01 and gm >= 0.9995, (gw, gm)
    assert sw <= 0.01 and sm >= 0.999, (sw, sm)


def test_link_bad_input_and_degenerate_series():
    tr = _tracks_truth(3, n_frames=2, W=10.0, L=10.0)
    with pytest.raises(ValueError, match="frame"):
        link(tr.drop(columns="frame"))
    with pytest.raises(ValueError, match="search_range"):
        link(tr, search_range=0)
    with pytest.raises(ValueError, match="step"):
        link(tr, step=0.0)
    one = tr[tr["frame"] == 0]
    out = link(one.drop(columns="truth"), step=2.5).tracks
    assert (out["particle"] == -1).all()
    # a callable prediction is used as given (the true field)
    out = link(tr.drop(columns="truth"), step=2.5,
               predict=lambda y, z: 2.5 * 0.5 * (1 + erf((y - (20 + 0.5 * z)) / 1.5))).tracks
    out["truth"] = tr["truth"].to_numpy()
    n, wrong, possible = _link_errors(out)
    assert wrong == 0 and n >= 0.98 * possible
