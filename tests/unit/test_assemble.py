# SPDX-License-Identifier: LGPL-2.1-or-later
"""Assembly of node normals and elements into patches (NagataWB.patches.assemble, numpy
only): shared mesh edges end with one curve."""
import numpy as np

from core.nagata import TRI_EDGES
from NagataWB.patches.assemble import Assembly


def _two_faces(normal_1, normal_2):
    """Two triangles on two faces sharing mesh edge 1-2; face 2 has its own normals there."""
    nodes = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.2]])
    asm = Assembly(nodes, size=2.0)
    up = np.tile([0.0, 0.0, 1.0], (3, 1))
    asm.add_face(1, [0, 1, 2], up, [[0, 1, 2]], np.zeros((0, 4), int))
    asm.add_face(2, [1, 2, 3], np.array([normal_1, normal_2, [0.0, 0.0, 1.0]]), [[1, 3, 2]],
                 np.zeros((0, 4), int))
    return asm


def _shared_c(model):
    b = model.blocks["tri"]
    out = []
    for p, conn in enumerate(b["conn"]):
        for e, (i, j) in enumerate(TRI_EDGES):
            if {int(conn[i]), int(conn[j])} == {1, 2}:
                out.append(b["c"][p, e])
    return out


def test_disagreeing_shared_edge_gets_the_mean_curve():
    asm = _two_faces(np.array([0.3, 0.0, 1.0]) / np.linalg.norm([0.3, 0.0, 1.0]),
                     np.array([-0.3, 0.0, 1.0]) / np.linalg.norm([-0.3, 0.0, 1.0]))
    model = asm.build()
    ca, cb = _shared_c(model)
    assert np.array_equal(ca, cb) and np.linalg.norm(ca) > 1e-3
    assert asm.averaged_edges == 1


def test_agreeing_shared_edge_is_left_alone():
    asm = _two_faces([0.0, 0.0, 1.0], [0.0, 0.0, 1.0])
    model = asm.build()
    ca, cb = _shared_c(model)
    assert np.array_equal(ca, cb) and asm.averaged_edges == 0


def test_a_folding_ear_corner_gets_straighter_curves_on_both_sides():
    """An ear (three nodes on a curved boundary, gmsh's Block.stp planes) whose side A-B
    bows towards its chord A-C: its curve leaves A along the chord, the corner folds.
    Both edges at that corner are halved until it no longer does, on every patch that
    shares them (the neighbour across A-B keeps the same curve)."""
    from core.nagata import inverted_corners
    from NagataWB.patches.assemble import _mesh_edges, _straighten_folds
    nodes = np.array([[0.0, 0.0, 0.0], [1.0, 0.05, 0.0], [2.0, 0.0, 0.0], [0.5, 1.0, 0.0]])
    up = np.tile([0.0, 0.0, 1.0], (2, 3, 1))
    conn = np.array([[0, 2, 1], [0, 1, 3]])     # the ear A, C, B and a neighbour A, B, D
    c = np.zeros((2, 3, 3))
    c[0, 2] = c[1, 0] = [0.0, 0.1, 0.0]          # A-B bows towards the chord
    c[0, 1] = [0.0, -0.1, 0.0]                   # C-B too
    assert inverted_corners(nodes[conn], c, up, TRI_EDGES)[0].any()
    built = [("tri", conn, up, c, np.array([1, 2]))]
    changed = _straighten_folds(built, _mesh_edges(built, len(nodes)), nodes)
    assert changed.sum() == 2
    assert not inverted_corners(nodes[conn], c, up, TRI_EDGES).any()
    assert np.array_equal(c[0, 2], c[1, 0]) and 0 < np.linalg.norm(c[0, 2]) < 0.1


def test_sound_corners_are_left_alone():
    from NagataWB.patches.assemble import _mesh_edges, _straighten_folds
    nodes = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    conn = np.array([[0, 1, 2]])
    c = np.zeros((1, 3, 3))
    c[0, 1] = [-0.1, -0.1, 0.0]                  # the hypotenuse bulges outwards
    built = [("tri", conn, np.tile([0.0, 0.0, 1.0], (1, 3, 1)), c, np.array([1]))]
    before = c.copy()
    assert not _straighten_folds(built, _mesh_edges(built, len(nodes)), nodes).any()
    assert np.array_equal(c, before)


def test_a_sliver_cell_folded_inside_by_its_curved_side_is_straightened():
    """A tapered grid cell along a curved CAD edge (gmsh_Top.brep's cylinder 119: 11.5 mm
    long, 0.035 to 0.096 mm wide) whose long side bulges 0.1 into it: the side crosses
    the one across it and the patch's normal turns over inside it, not at a corner."""
    from core.nagata import QuadPatches, folded_inside
    from NagataWB.patches.assemble import _mesh_edges, _straighten_folds
    nodes = np.array([[0.0, 0.0, 0.0], [11.5, 0.0, 0.0], [11.5, 0.035, 0.0], [0.0, 0.096, 0.0]])
    conn = np.array([[0, 1, 2, 3]])
    up = np.tile([0.0, 0.0, 1.0], (1, 4, 1))
    c = np.zeros((1, 4, 3))
    c[0, 0] = [0.0, -0.4, 0.0]                   # side 0-1 bulges -c/4 = 0.1 into the cell
    assert folded_inside(QuadPatches(nodes[conn], c, up))[0]
    assert not folded_inside(QuadPatches(nodes[conn], np.zeros_like(c), up))[0]
    built = [("quad", conn, up, c, np.array([1]))]
    assert _straighten_folds(built, _mesh_edges(built, len(nodes)), nodes).sum() == 1
    assert not folded_inside(QuadPatches(nodes[conn], c, up))[0]
    assert 0 < np.linalg.norm(c[0, 0]) < 0.4


def test_a_quad_with_two_sides_on_one_arc_is_cut_at_its_flat_corner():
    """A free quad with two sides along one circular CAD edge (gmsh_model1.igs's plane
    22): their curves follow the arc, so they run straight on through the node between
    them, and the patch has no normal there (180 deg measured).  It becomes two
    triangles cut from that corner; the sides keep their curves (the neighbour's), the
    diagonal is straight on a plane; quads of other faces are left alone."""
    from core.model import ContactModel
    from core.nagata import QUAD_EDGES, inverted_corners, tangent_edge_c
    from NagataWB.patches.assemble import split_inverted_quads
    R = 100.0
    arc = [np.radians(a) for a in (10.0, 20.0, 30.0)]
    a, b, cc = (R * np.array([np.cos(t), np.sin(t), 0.0]) for t in arc)
    d = 0.6 * b
    nodes = np.array([a, b, cc, d, a + [0, 0, 10], b + [0, 0, 10], cc + [0, 0, 10], d + [0, 0, 10]])
    model = ContactModel(nodes)
    up = np.tile([0.0, 0.0, 1.0], (2, 4, 1))
    c = np.zeros((2, 4, 3))
    for e, (i, j) in enumerate(QUAD_EDGES[:2]):        # sides A-B and B-C on the arc
        # (the curve of a sharp CAD edge: from the edge's tangents, as assembly builds it)
        c[:, e] = tangent_edge_c(nodes[i], nodes[j], [-nodes[i][1], nodes[i][0], 0.0],
                                 [-nodes[j][1], nodes[j][0], 0.0])
    model.add_patches("quad", [[0, 1, 2, 3], [4, 5, 6, 7]], up, c, [1, 2])
    assert inverted_corners(nodes[[[0, 1, 2, 3]]], c[:1], up[:1], QUAD_EDGES)[0, 1]
    assert split_inverted_quads(model, {1}).tolist() == [0]
    q, t = model.blocks["quad"], model.blocks["tri"]
    assert q["face"].tolist() == [2] and np.array_equal(q["c"][0], c[1])
    assert t["face"].tolist() == [1, 1]
    assert sorted(map(sorted, t["conn"].tolist())) == [[0, 1, 3], [1, 2, 3]]
    assert not inverted_corners(nodes[t["conn"]], t["c"], t["normals"], TRI_EDGES).any()
    for p, conn in enumerate(t["conn"]):
        for e, (i, j) in enumerate(TRI_EDGES):
            pair = {int(conn[i]), int(conn[j])}
            want = c[0, 0] if pair == {0, 1} else c[0, 1] if pair == {1, 2} else np.zeros(3)
            assert np.allclose(t["c"][p, e], want)
    # the two triangles cover the quad (counter-clockwise about the normal, as it was)
    x = nodes[t["conn"]]
    assert (np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])[:, 2] > 0).all()
    # face 2's quad, the same, was left alone until asked for; then nothing is left to cut
    assert split_inverted_quads(model, {1, 2}).tolist() == [0]
    assert len(split_inverted_quads(model, {1, 2})) == 0


def test_straightening_leaves_the_curves_of_faces_it_must_keep():
    """The ear of test_a_folding_ear_corner_gets_straighter_curves_on_both_sides, its
    side A-B shared with face 2: kept (conversion.checking.Checking.straighten keeps a neighbour that
    straightening put out of tolerance), only the ear's own side C-B is straightened."""
    from core.model import ContactModel
    from NagataWB.patches.assemble import straighten_folds
    nodes = np.array([[0.0, 0.0, 0.0], [1.0, 0.05, 0.0], [2.0, 0.0, 0.0], [0.5, 1.0, 0.0]])
    up = np.tile([0.0, 0.0, 1.0], (2, 3, 1))
    c = np.zeros((2, 3, 3))
    c[0, 2] = c[1, 0] = [0.0, 0.1, 0.0]
    c[0, 1] = [0.0, -0.1, 0.0]
    for keep, changed in (((), 2), ({2}, 1)):
        model = ContactModel(nodes)
        model.add_patches("tri", [[0, 2, 1], [0, 1, 3]], up, c, [1, 2])
        n, patches = straighten_folds(model, {1}, keep)
        assert n == changed
        cc = model.blocks["tri"]["c"]
        assert np.array_equal(cc[0, 2], cc[1, 0])
        assert np.array_equal(cc[1, 0], c[1, 0]) == bool(keep)
        assert patches["tri"].tolist() == [True, not keep]


def test_a_cusp_quads_sides_at_its_corner_are_made_straight_on_both_faces():
    """A collapsed quad [P, B, C, P] at a cusp whose sides P-B and C-P both leave P along
    one tangent (their curves bend so): its patch has no normal at P.  straighten_cusp_sides
    makes those two sides straight, on the neighbour's triangle across P-C too (one curve
    per mesh edge); the side B-C and the neighbour's other sides keep theirs, and a cusp
    quad of another face is left alone."""
    from core.model import ContactModel
    from NagataWB.patches.assemble import straighten_cusp_sides
    # P at the origin, B and C 10 along x, 1 apart in y; D beyond C for the neighbour
    nodes = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 1.0, 0.0], [10.0, 3.0, 0.0]])
    model = ContactModel(nodes)
    up = np.tile([0.0, 0.0, 1.0], (1, 4, 1))
    c = np.zeros((1, 4, 3))
    c[0, 0] = [0.0, -0.5, 0.0]      # P-B: curve c of the quad's edge slot 0 (0, 1)
    c[0, 1] = [0.3, 0.0, 0.0]       # B-C
    c[0, 2] = [0.0, 0.5, 0.0]       # C-P, slot 2 is (3, 2): P to C
    model.add_patches("quad", [[0, 1, 2, 0]], up, c, 1)
    tc = np.zeros((1, 3, 3))
    tc[0, 0] = [0.0, 0.5, 0.0]      # P-C on the neighbour (slot 0: (0, 1))
    tc[0, 1] = [0.2, 0.0, 0.0]      # C-D
    model.add_patches("tri", [[0, 2, 3]], np.tile([0.0, 0.0, 1.0], (1, 3, 1)), tc, 2)
    n, changed = straighten_cusp_sides(model, {0}, {1})
    q, t = model.blocks["quad"]["c"], model.blocks["tri"]["c"]
    assert n == 2 and changed["quad"].all() and changed["tri"].all()
    assert np.array_equal(q[0, 0], [0, 0, 0]) and np.array_equal(q[0, 2], [0, 0, 0])
    assert np.array_equal(q[0, 1], [0.3, 0.0, 0.0]) and np.array_equal(t[0, 1], [0.2, 0.0, 0.0])
    assert np.array_equal(t[0, 0], [0, 0, 0])
    # the flat element P, B, C: a normal at P, the plane's
    normal = model.patches("quad", 1).position_normal(np.array([1e-6]), np.array([0.5]))[1]
    assert abs(normal[0, 0, 2]) > 1.0 - 1e-9, normal
    # not a face asked for: nothing changes
    assert straighten_cusp_sides(model, {0}, {3})[0] == 0


def _fan(lift):
    """Four triangles of a diamond (diagonals a-b and d-e, 2 long) around a node c near the
    middle of a-b (a cap: a, c, b nearly on a line), c lifted by `lift` off the plane
    z = 0 whose normal the nodes carry."""
    x = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 0.02, lift], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0]])
    tri = np.array([[0, 1, 2], [1, 0, 3], [0, 2, 4], [2, 1, 4]])
    return x, tri, np.tile([0.0, 0.0, 1.0], (len(x), 1))


def test_a_triangle_tilted_off_its_nodes_normals_is_flipped_with_its_neighbour():
    """A cap whose plane stands 68 deg off its nodes' normals (its three nodes nearly on
    a line, the middle one 0.05 above the others) has its long side flipped: the two new
    triangles lie within the tilt limit, turn the way the old ones did, and the mesh
    covers the same square."""
    from NagataWB.patches.assemble import FLIP_TILT_DEG, _facet_tilts, flip_tilted_triangles
    x, tri, normals = _fan(0.05)
    before, _ = _facet_tilts(x, tri, normals)
    assert before.max() > 60.0
    out, flips = flip_tilted_triangles(x, tri, normals)
    assert flips == 1
    after, facet = _facet_tilts(x, out, normals)
    assert after.max() < FLIP_TILT_DEG and (facet[:, 2] > 0).all()
    assert np.isclose(np.linalg.norm(facet, axis=1).sum() / 2, 2.0, rtol=0.01)   # the diamond's
    # the side a-b is gone, the side c-d is there
    sides = {frozenset(map(int, (t[i], t[(i + 1) % 3]))) for t in out for i in range(3)}
    assert frozenset((0, 1)) not in sides and frozenset((2, 3)) in sides


def test_triangles_within_the_tilt_limit_and_boundary_sides_are_not_flipped():
    """The same fan in its plane (tilt 0) is left as it is; a tilted cap on the boundary
    (no triangle across its long side) is too, and one whose flip would fold (the node
    across lying on the cap's side of its long side) is not flipped."""
    from NagataWB.patches.assemble import flip_tilted_triangles
    x, tri, normals = _fan(0.0)
    out, flips = flip_tilted_triangles(x, tri, normals)
    assert flips == 0 and np.array_equal(out, tri)
    x, tri, normals = _fan(0.05)
    out, flips = flip_tilted_triangles(x, tri[[0, 2, 3]], normals)
    assert flips == 0
    x[3] = [4.0, -0.01, 0.0]       # d past b: the quad a, d, b, c is not convex
    out, flips = flip_tilted_triangles(x, tri[:2], normals)
    assert flips == 0


def test_a_collapsed_triangle_across_a_tilted_one_is_left_alone():
    """The triangle across the tilted cap's long side is collapsed (its third corner one
    of the side's): no flip, no error."""
    from NagataWB.patches.assemble import flip_tilted_triangles
    x, tri, normals = _fan(0.05)
    tri = tri.copy()
    tri[1] = [1, 0, 0]
    out, flips = flip_tilted_triangles(x, tri, normals)
    assert flips == 0 and np.array_equal(out, tri)
