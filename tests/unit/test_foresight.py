# SPDX-License-Identifier: LGPL-2.1-or-later
"""conversion.foresight.PassForesight on made-up passes: a pass costs the faces it meshes
again, at the cost they had when last meshed times the growth of their patches, and the
rest of the pass grown with all the patches."""
import numpy as np
import pytest

from NagataWB.conversion.foresight import SAFETY, PassForesight

FACE_EDGES = {1: [1, 2], 2: [2, 3], 3: [3, 4]}
PLANS = {1: {"route": "grid", "counts": [4, 4]}, 2: {"route": "occ", "size": np.array([1.0, 2.0])},
         3: {"route": "plane"}}
COUNTS = {1: 4, 2: 4, 3: 6, 4: 6}
ESTIMATES = {1: 16, 2: 100, 3: 50}
SECONDS = {1: {"mesh": 1.0, "verify": 2.0}, 2: {"mesh": 4.0, "verify": 6.0}, 3: {"mesh": 2.0, "verify": 1.0}}


def first_pass():
    f = PassForesight(FACE_EDGES)
    # 20 s in all: 5 s of wall time meshing (2 workers side by side: 7 face-seconds),
    # 9 s measuring, 6 s the rest
    f.record(PLANS, COUNTS, ESTIMATES, {}, SECONDS, 20.0, 5.0, 9.0)
    return f


def test_a_pass_that_changes_nothing_costs_its_rest_only():
    f = first_pass()
    assert f.floor() == pytest.approx(6.0)
    assert f.foresee(PLANS, COUNTS, ESTIMATES) == pytest.approx(SAFETY * 6.0)


def test_a_face_meshed_again_costs_its_last_cost_times_its_growth():
    f = first_pass()
    plans = dict(PLANS) | {2: {"route": "occ", "size": np.array([0.5, 1.0])}}
    estimates = dict(ESTIMATES) | {2: 400}          # 4 times the patches
    grow = sum(estimates.values()) / sum(ESTIMATES.values())
    expected = 6.0 * grow + (5.0 / 7.0) * 4.0 * 4 + 1.0 * 6.0 * 4
    assert f.foresee(plans, COUNTS, estimates) == pytest.approx(SAFETY * expected)


def test_a_changed_edge_count_meshes_both_its_faces_again():
    f = first_pass()
    counts = dict(COUNTS) | {3: 8}                  # edge 3: faces 2 and 3
    expected = 6.0 + (5.0 / 7.0) * (4.0 + 2.0) + (6.0 + 1.0)
    assert f.foresee(PLANS, counts, ESTIMATES) == pytest.approx(SAFETY * expected)


def test_a_face_keeps_the_cost_of_the_pass_that_last_meshed_it():
    f = first_pass()
    plans = dict(PLANS) | {1: {"route": "grid", "counts": [8, 8]}}
    estimates = dict(ESTIMATES) | {1: 64}
    # pass 2 re-meshes face 1 only: faces 2 and 3 spend (almost) nothing
    after = {1: {"mesh": 1.5, "verify": 4.0}, 2: {"mesh": 4.0, "verify": 6.01}, 3: {"mesh": 2.0, "verify": 1.01}}
    f.record(plans, COUNTS, estimates, SECONDS, after, 10.0, 0.5, 2.0)
    # pass 3 re-meshes face 2: its cost is still the first pass's
    plans3 = dict(plans) | {2: {"route": "occ", "size": np.array([0.7, 1.0])}}
    expected = 7.5 + 1.0 * 4.0 + 1.0 * 6.0          # (mesh share: 0.5 s wall for 0.5 face-s)
    assert f.foresee(plans3, COUNTS, estimates) == pytest.approx(SAFETY * expected)
