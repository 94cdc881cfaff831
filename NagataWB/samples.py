# SPDX-License-Identifier: LGPL-2.1-or-later
"""Where documents saved before the package was split into folders look for their proxy
(SampleTool was NagataWB.samples.SampleTool): FreeCAD stores a proxy's module path in the document.
New code imports NagataWB.objects.samples."""
from NagataWB.objects.samples import SampleTool  # noqa: F401
