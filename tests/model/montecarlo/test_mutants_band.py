"""Tests killing the survivors of the mutation run of model/montecarlo/band.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes."""

import dataclasses

import numpy as np
import pytest

from model import load_scene
from model.montecarlo.band import bucket_parameters, weakest_band
from model.montecarlo.mesh import build_mesh
from tests.model.montecarlo.naive import scipy_band


def test_band_target_length_and_frozen():
    """On a mesh of a few dozen nodes: the band ends on one of the mesh's targets (its
    last node), its length is the sum of its segments' lengths, and it is frozen."""
    m = build_mesh(load_scene("split_glass"), 0, scale=20.0)
    R = np.random.default_rng(5).uniform(size=m.n_edges)
    b = weakest_band(m, R)
    assert b.strength == pytest.approx(scipy_band(m, R)[0], rel=1e-9)
    assert b.target == int(b.nodes[-1]) and b.target in set(np.asarray(m.targets).tolist())
    assert b.nodes.size >= 3 and b.target != int(b.nodes[1])
    seg = np.sqrt(((b.path[1:] - b.path[:-1]) ** 2).sum(axis=1))
    assert b.length == pytest.approx(seg.sum(), rel=1e-12)
    assert b.length > np.abs(b.path[-1, 1] - b.path[0, 1])     # longer than its z extent alone
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.strength = 0.0


def test_bucket_parameters_width_count_and_cap():
    """Bucket width 0.4 x the mean weight (1.0 without weights), the count the power of
    two above max / width + 2 (at least 2); where that passes ``max_buckets - 1`` the width
    becomes max / (max_buckets - 2) and the count ``max_buckets`` (default 2^22)."""
    p = bucket_parameters(np.full(10, 2.0))
    assert p.delta == pytest.approx(0.8) and p.nbuckets == 8            # 2 / 0.8 + 2 = 4.5: 8
    z = bucket_parameters(np.zeros(5))
    assert z.delta == 1.0 and z.nbuckets == 2
    # need = 13.5 + 2 = 15.5 > 16 - 1: rescaled to need 16 exactly
    w = np.r_[np.full(5, 1.0), np.zeros(22)]                            # max / mean = 5.4
    c = bucket_parameters(w, max_buckets=16)
    assert c.delta == pytest.approx(1.0 / 14) and c.nbuckets == 16
    big = np.zeros(3_000_000)
    big[0] = 1.0                                                        # max / (0.4 mean) = 7.5e6 > 2^22
    d = bucket_parameters(big)
    assert d.delta == pytest.approx(1.0 / (2 ** 22 - 2)) and d.nbuckets == 2 ** 22
