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
