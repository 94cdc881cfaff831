# SPDX-License-Identifier: LGPL-2.1-or-later
"""FreeCAD document objects: the parametric contact surface (feature), the sample tools
(samples) and the proxy base they share (proxy)."""
