# SPDX-License-Identifier: LGPL-2.1-or-later
"""Import paths shared by the benchmark scripts (compare, scaling, seed_reproduction,
methods): the repository root (core, NagataWB), this folder (evaluator, methods) and
FreeCAD's library folder.  `import _paths` first; ROOT and BENCH are the two folders."""
import os
import sys

BENCH = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(BENCH)
FREECAD_LIBS = ("/usr/lib/freecad-python3/lib", "/usr/lib/freecad/lib")

for _path in (ROOT, BENCH):
    if _path not in sys.path:
        sys.path.insert(0, _path)
for _lib in FREECAD_LIBS:
    if os.path.isdir(_lib) and _lib not in sys.path:
        sys.path.append(_lib)
