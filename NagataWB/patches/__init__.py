# SPDX-License-Identifier: LGPL-2.1-or-later
"""Stages 5 and 6: exact normals at the nodes, sharp and smooth CAD edges joined, one
Nagata patch per element (assemble)."""
