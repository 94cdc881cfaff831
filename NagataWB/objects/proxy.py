# SPDX-License-Identifier: LGPL-2.1-or-later
"""Base of the Python proxies FreeCAD stores with a document object or view provider."""


class StatelessProxy:
    """A proxy that keeps nothing of its own in the document (everything it needs is in
    its object's properties).  FreeCAD 0.20 saves proxies through __getstate__ and
    __setstate__, 1.x through dumps and loads: both pairs are here."""

    def __getstate__(self):
        return None

    def __setstate__(self, state):
        return None

    def dumps(self):
        return None

    def loads(self, state):
        return None
