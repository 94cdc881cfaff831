# SPDX-License-Identifier: LGPL-2.1-or-later
"""FreeCAD and Part for the tests, imported the one safe way (NagataWB.cadinput.cad.import_freecad);
tests are skipped where FreeCAD is not installed."""
import pytest

from NagataWB.cadinput.cad import import_freecad

try:
    FreeCAD, Part = import_freecad()
except ImportError as exc:  # pragma: no cover - only on machines without FreeCAD
    pytest.skip(f"FreeCAD not importable: {exc}", allow_module_level=True)
Vector = FreeCAD.Vector
