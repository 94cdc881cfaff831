# SPDX-License-Identifier: LGPL-2.1-or-later
"""Stage 7: every patch measured against its exact CAD face (verify; free-form faces
evaluated in numpy by bspline), gaps and orientation between neighbours."""
