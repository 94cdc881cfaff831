# SPDX-License-Identifier: LGPL-2.1-or-later
"""meshplan on synthetic topologies: chains, rings, a box, seams, triangles."""
import itertools
import random

import pytest

from NagataWB.meshing import meshplan
from NagataWB.meshing.meshplan import PlanError, check_counts, plan_edge_counts


def quad(index, edges, structured=True, **kw):
    return dict(index=index, edges=list(edges), structured=structured, **kw)


def box_faces():
    # edges 1..12 of a cube: x-parallel 1-4, y-parallel 5-8, z-parallel 9-12
    return [quad(1, [1, 5, 2, 6]),      # z = 0: x, y, x, y
            quad(2, [3, 7, 4, 8]),      # z = 1
            quad(3, [1, 9, 3, 10]),     # y = 0: x, z, x, z
            quad(4, [2, 11, 4, 12]),    # y = 1
            quad(5, [5, 9, 7, 11]),     # x = 0: y, z, y, z
            quad(6, [6, 10, 8, 12])]    # x = 1


def test_chain_of_quads_propagates_the_largest_request():
    # faces side by side: rungs 1..5, rails 10+k and 20+k
    faces = [quad(k, [k, 10 + k, k + 1, 20 + k]) for k in range(1, 5)]
    counts = plan_edge_counts(faces, {3: 9, 11: 2, 24: 5})
    assert {counts[k] for k in range(1, 6)} == {9}           # one class of rungs
    assert counts[11] == counts[21] == 2
    assert counts[14] == counts[24] == 5
    assert counts[12] == counts[22] == 1                      # default
    assert check_counts(faces, counts) == []


def test_ring_closes_on_itself():
    # a ring of 6 quads (like the side of a prism): rung 6 is rung 0 again
    faces = [quad(k, [k, 10 + k, (k + 1) % 6, 20 + k]) for k in range(6)]
    counts = plan_edge_counts(faces, {4: 3, 12: 7})
    assert {counts[k] for k in range(6)} == {3}
    assert counts[12] == counts[22] == 7
    assert check_counts(faces, counts) == []


def test_box_three_classes():
    faces = box_faces()
    counts = plan_edge_counts(faces, {1: 4, 7: 6, 12: 2, 9: 3})
    assert [counts[e] for e in (1, 2, 3, 4)] == [4] * 4
    assert [counts[e] for e in (5, 6, 7, 8)] == [6] * 4
    assert [counts[e] for e in (9, 10, 11, 12)] == [3] * 4
    assert check_counts(faces, counts) == []


def test_unstructured_faces_only_share_counts():
    faces = [quad(1, [1, 2, 3, 4], structured=False), quad(2, [3, 5, 6, 7])]
    counts = plan_edge_counts(faces, {1: 8, 3: 2, 5: 4})
    assert counts[1] == 8 and counts[3] == 2       # face 1 does not tie 1 to 3
    assert counts[6] == counts[3] == 2 and counts[7] == counts[5] == 4   # face 2 ties them
    many_sided = [quad(1, [1, 2, 3, 4, 5])]           # 5 sides: not structurable
    assert plan_edge_counts(many_sided, {1: 3}) == {1: 3, 2: 1, 3: 1, 4: 1, 5: 1}


def test_seam_face_with_even_multiples():
    # multiples (a face cut in m pieces needs counts divisible by m): the mesher no longer
    # cuts periodic faces (face_topology gives (1, 1)), but the planner keeps the rule
    faces = [quad(1, [1, 2, 3, 2], multiples=(2, 1)), quad(2, [1], structured=False),
             quad(3, [3], structured=False)]
    counts = plan_edge_counts(faces, {1: 15, 3: 12, 2: 5})
    assert counts == {1: 16, 2: 5, 3: 16}
    assert check_counts(faces, counts) == []
    assert check_counts(faces, {1: 15, 2: 5, 3: 15}) == [
        "face 1: edge 1 count 15 is not a multiple of 2",
        "face 1: edge 3 count 15 is not a multiple of 2"]


def test_face_requests_per_direction():
    faces = [quad(7, [1, 2, 3, 4])]
    counts = plan_edge_counts(faces, {1: 2}, face_requests={7: (5, 3)})
    assert counts == {1: 5, 2: 3, 3: 5, 4: 3}


def test_triangle_ties_the_apex_sides():
    # a triangle next to a quad: the quad ties 1 and 3; the triangle (1, 5, 6)
    faces = [quad(1, [1, 2, 3, 4]), quad(2, [1, 5, 6])]
    counts = plan_edge_counts(faces, {1: 6, 5: 6, 6: 2})
    # 1 and 5 (corner 1) are closest: they are tied, 6 keeps its own count
    assert counts[1] == counts[5] == counts[3] == 6 and counts[6] == 2
    assert meshplan.choose_apex(faces[1], counts) == 1
    assert check_counts(faces, counts) == []
    # a given apex is obeyed: corner 0 ties sides 2 (edge 6) and 0 (edge 1)
    faces[1]["apex"] = 0
    counts = plan_edge_counts(faces, {1: 6, 5: 6, 6: 2})
    assert counts[6] == counts[1] == 6
    assert check_counts(faces, counts) == []


def test_pole_face_counts_follow_requests():
    # a cone with apex: degenerate 1, seam 2 twice, base 3
    faces = [quad(1, [1, 2, 3, 2], multiples=(2, 1)), quad(2, [3], structured=False)]
    counts = plan_edge_counts(faces, {3: 9, 2: 4})
    assert counts == {1: 10, 2: 4, 3: 10}


def test_errors_are_named():
    with pytest.raises(PlanError, match="edge 99 has a requested count but belongs to no face"):
        plan_edge_counts([quad(1, [1, 2, 3, 4])], {99: 3})
    with pytest.raises(PlanError, match="edge 2: requested count 0 is below 1"):
        plan_edge_counts([quad(1, [1, 2, 3, 4])], {2: 0})
    with pytest.raises(PlanError, match="face 1: multiples"):
        plan_edge_counts([quad(1, [1, 2, 3, 4], multiples=(0, 1))], {})


def test_random_quad_grids_are_consistent_and_minimal():
    rng = random.Random(4)
    for trial in range(30):
        # an m x n grid of quads with random requests on random edges
        m, n = rng.randint(1, 5), rng.randint(1, 5)
        h = {(i, j): ("h", i, j) for i in range(m + 1) for j in range(n)}
        v = {(i, j): ("v", i, j) for i in range(m) for j in range(n + 1)}
        faces = []
        for i, j in itertools.product(range(m), range(n)):
            faces.append(quad((i, j), [h[i, j], v[i, j + 1], h[i + 1, j], v[i, j]],
                              structured=rng.random() < 0.8))
        edges = list(h.values()) + list(v.values())
        req = {e: rng.randint(1, 9) for e in rng.sample(edges, rng.randint(0, len(edges)))}
        counts = plan_edge_counts(faces, req)
        assert check_counts(faces, counts) == []
        assert all(counts[e] >= req.get(e, 1) for e in edges)
        # minimal: every count is some request of its class (or the default)
        assert all(counts[e] in set(req.values()) | {1} for e in edges)
