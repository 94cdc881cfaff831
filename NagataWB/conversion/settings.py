# SPDX-License-Identifier: LGPL-2.1-or-later
"""The conversion's settings: the thresholds and factors its stages share, each with
why it has its value (the measurements that set it)."""

class PassOverTime(Exception):
    """A refinement pass was still meshing at the time limit (see conversion.meshing.Meshing._poll)."""


# a failed face whose CAD edges lie off its surface by this share of its largest distance
# error or more, a gap that alone uses this share of a tolerance, is reported as failed
# by that gap
BOUNDARY_GAP_SHARE = 0.5
# a face whose miss its gap explains is not refined where its worst patch lies within
# this many of its mean elements of its CAD edges: finer elements there only tilt more
# against the gap (gmsh_wrenchnut.stp's two gapped B-spline grids went 18 524 -> 53 400
# patches and 0.443 -> 0.620 deg, their worst patches beside an edge)
GAP_MISS_REACH = 3.0
# a patch normal this far from the surface's is a fold of the patch, not an approximation error
FOLD_DEG = 30.0
# a cusp face whose patches turn by more than this gets the sides at its cusp corners
# straightened at the end (Checking.straighten), folded or not
CUSP_STRAIGHTEN_DEG = 10.0
# a B-spline face's edge node is moved onto the point all its faces share only within
# this many times its largest distance from them (_nodes_on_faces)
COMMON_POINT_REACH = 3.0
# ... and by at most this share of the spacing to the nodes beside it along its edges
COMMON_POINT_SPACING = 0.2
# gaps between a face and its edge nodes under this share of the part's size are left
# alone (_ramp_gaps), and interior lifts under it are not made
RAMP_MIN_GAP = 1e-7
# the pass past the time limit that re-meshes folded faces alone stops meshing at this
# many times the limit (its last pass kept)
FOLD_PASS_SLACK = 1.15
# a surface recognised by fitting is accepted only if it lies off the face by less than
# this share of each admissible error (_checked_fit; issue 24: "far below", "say under a
# tenth of it")
FIT_SHARE = 0.1
# a face meshed by its rule's metric has no boundary spacing finer than this share of the
# rule's element in that metric (else it is laid out at aspect one: _metric_fits)
METRIC_BOUNDARY_SHARE = 0.5
# a free triangle layout in the rule's metric targets this share of the rule's element:
# a free mesh's triangles span up to about 1.2 sizes (cylinder with holes: at the rule's
# size its interior triangles missed at 0.15 deg, spanning 24 deg where the rule's step
# is 22.5; at 0.8 it converged in 669 triangles, at 1.0 it stalled)
METRIC_TRI_SIZE = 0.8
# a four-sided free-form face is laid out as a grid of the transfinite map of its sides
# (sizing.tensor_steps) where that needs at most this many times the
# patches its free layout is estimated at: a free layout's estimate is its first pass's,
# and it is refined where it misses (the B-spline sheets of bench/uv_grid_sweep.py:
# 3 616 to 9 880 free triangles, failed, against 2 070 to 4 608 quads of the grid, met)
TENSOR_SHARE = 1.5
# ... whose sides meet in (u, v) within this share of its parameter box at every corner
TENSOR_CORNER_SHARE = 1e-3
# ... and whose corners are no sharper than this (a grid's cells collapse at a sharp one)
TENSOR_MIN_CORNER_DEG = 30.0
# element size growth away from a plane's boundary (size = boundary spacing + this x distance)
PLANE_GRADING = 1.0
# a structured face whose paired count exceeds what its edges need by this factor (and
# slack) is meshed freely: the chain of grids carrying that count stops there
CHAIN_RATIO, CHAIN_SLACK = 3.0, 8
# a folded face meshed freely gets elements at most this much finer than its own rule's
# (its curved boundary's spacing, else: see mesh_plan)
FALLBACK_FINER = 4.0
# a graded plane's edge spacing at most this times the size grown from the rest of its boundary
QUALITY_JUMP = 2.0
# a free curved face whose finest boundary spacing is this many times below its element
# size grows its elements from the boundary at PLANE_GRADING (see mesh_plan)
GROW_RATIO = 4.0
# a face whose error fell slower than step^SLOW_ORDER in each of its last two refinements
# is not refined further (the mesh is not what limits it)
SLOW_ORDER = 0.5
# a free-form face whose worst ratio stays but whose missing patches fell below this share
# of the last pass's is still refined: remeshed freely, its worst element moves (the
# B-spline sheet of models.bspline_sheet: 87, 40, 34, 14 patches missing, the worst 2.38,
# 1.72, 1.71, 1.71 times the tolerance, each time somewhere else)
FEWER_MISSES = 0.7
# ... or whose worst patch is more than this many of its map's local sizes from the last
# pass's worst (the sheet's in-process copy: the worst at 1.47, 1.38, 1.28 times the
# tolerance, each somewhere else, while its misses went 22, 3, 8)
WORST_MOVED = 4.0
# a free-form face's size map shrinks where patches miss by (ratio / MAP_AIM)^(1 / MAP_ORDER).
# (Free-form patches' normal error falls as the square of their size, but order 2 with an
# aim of 0.9 refined a face of gmsh_periodic_u_cst.step whose CAD edges lie off it from
# 8 404 to 30 796 triangles in one pass, which gmsh folded over itself: kept at 3 and 1.)
MAP_ORDER = 3.0
MAP_AIM = 1.0

# on cones the radial error is measured where r' is at least this share of its largest value
APEX_RADIAL_FLOOR = 1e-2
