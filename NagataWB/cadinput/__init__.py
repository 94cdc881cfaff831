# SPDX-License-Identifier: LGPL-2.1-or-later
"""Stages 1 and 2 of the conversion: read and sew the CAD shape (cad), recognise each
face's surface type and parameters (recognize)."""
