# SPDX-License-Identifier: LGPL-2.1-or-later
"""Planning._grids_again: a curved four-sided face whose chain of grids was broken is a
grid again where its opposite sides' planned counts came out alike, and stays free
where they did not (the counts reconciled by meshplan, as the mesher does)."""
from types import SimpleNamespace

from NagataWB.conversion.planning import Planning
from NagataWB.meshing.meshplan import plan_edge_counts


def state(kinds):
    """Faces side by side in a row (rungs 1..n+1, rails 10+k and 20+k), each free as a
    broken chain leaves it, of the given kinds."""
    n = len(kinds)
    topo = [dict(index=k, edges=[k, 10 + k, k + 1, 20 + k], structured=False) for k in range(1, n + 1)]

    def planned(face_plans, requests):
        faces = [dict(f, structured=face_plans[f["index"]]["structured"]) for f in topo]
        return faces, plan_edge_counts(faces, requests)

    plans = {k: {"quads": False, "structured": False, "size": 0.25} for k in range(1, n + 1)}
    s = SimpleNamespace(
        _planned=planned, chain_broken=set(plans), unstructured=set(plans), fallbacks=set(),
        infos=[SimpleNamespace(kind=k, surface=None if k == "freeform" else object()) for k in kinds])
    return s, plans


def test_a_broken_face_whose_opposite_sides_match_is_a_grid_again():
    s, plans = state(["torus", "torus"])
    # face 1: rungs 5 and 5, rails 12 and 12; face 2: rungs 5 and 30 (a fine neighbour)
    requests = {1: 5, 2: 5, 3: 30, 11: 12, 21: 12, 12: 12, 22: 12}
    Planning._grids_again(s, plans, requests)
    assert plans[1] == {"quads": True, "structured": True, "size": 0.25}
    assert 1 not in s.unstructured and 1 not in s.chain_broken
    assert plans[2]["structured"] is False and 2 in s.unstructured and 2 in s.chain_broken


def test_planes_free_form_faces_and_fallbacks_stay_free():
    s, plans = state(["plane", "freeform", "torus"])
    s.fallbacks.add(3)            # its grid folded once: free from then on
    requests = {k: 4 for k in (1, 2, 3, 4, 11, 12, 13, 21, 22, 23)}
    Planning._grids_again(s, plans, requests)
    assert all(not p["structured"] for p in plans.values())
    assert s.unstructured == {1, 2, 3}
