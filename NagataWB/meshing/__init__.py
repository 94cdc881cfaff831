# SPDX-License-Identifier: LGPL-2.1-or-later
"""Stages 3 and 4: element type and counts from the rules (sizing), counts agreed per CAD
edge (meshplan), the conforming mesh made by gmsh in a worker process (mesher,
mesh_worker)."""
