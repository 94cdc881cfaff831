# SPDX-License-Identifier: LGPL-2.1-or-later
"""Where documents saved before the package was split into folders look for their proxy
(ContactSurface was NagataWB.feature.ContactSurface): FreeCAD stores a proxy's module path in the document.
New code imports NagataWB.objects.feature."""
from NagataWB.objects.feature import ContactSurface  # noqa: F401
