# SPDX-License-Identifier: LGPL-2.1-or-later
"""Refining._worst_along_edges: a gapped face is not refined where its worst patch lies
along its CAD edges (within GAP_MISS_REACH of its mean elements)."""
from types import SimpleNamespace

import numpy as np

from NagataWB.conversion.refinement import Refining
from NagataWB.conversion.settings import GAP_MISS_REACH


def state(centres, ratios, patches=100):
    """A 10 x 10 square face (mean element 1 with 100 patches) bounded by four edges."""
    side = np.linspace(0.0, 10.0, 11)
    zero, ten = np.zeros_like(side), np.full_like(side, 10.0)
    edges = {1: np.column_stack([side, zero, zero]), 2: np.column_stack([ten, side, zero]),
             3: np.column_stack([side[::-1], ten, zero]), 4: np.column_stack([zero, side[::-1], zero])}
    return SimpleNamespace(patch_errors={1: (np.asarray(centres, float), np.asarray(ratios, float))},
                           edge_samples=edges, face_edges={1: [1, 2, 3, 4]},
                           faces=[SimpleNamespace(Area=100.0)], patch_counts={1: patches})


def along(s):
    return Refining._worst_along_edges(s, 1)


def test_the_worst_beside_an_edge():
    near = GAP_MISS_REACH - 0.5
    # (a smaller miss in the middle does not matter: the worst decides)
    s = state([[near, 5.0, 0.0], [5.0, 10.0 - near, 0.0], [5.0, 5.0, 0.0]], [3.0, 1.5, 1.2])
    assert along(s)


def test_the_worst_in_the_middle_keeps_the_face_refined():
    s = state([[0.5, 5.0, 0.0], [5.0, 5.0, 0.0]], [1.5, 3.0])
    assert not along(s)


def test_the_reach_scales_with_the_mean_element():
    # the same miss 2 from an edge: within reach with elements of 1, not with 1/4
    s = state([[2.0, 5.0, 0.0]], [2.0])
    assert along(s)
    s.patch_counts = {1: 1600}
    assert not along(s)


def test_no_miss_or_no_errors_kept_is_no_reason_to_stop():
    assert not along(state([[0.5, 5.0, 0.0]], [0.9]))
    s = state([[0.5, 5.0, 0.0]], [2.0])
    s.patch_errors = {}
    assert not along(s)
    # NaN ratios (a measure not defined) are not misses
    assert not along(state([[0.5, 5.0, 0.0]], [np.nan]))
