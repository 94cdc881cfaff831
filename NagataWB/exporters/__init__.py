# SPDX-License-Identifier: LGPL-2.1-or-later
"""Stage 8: one module per export format; the registry and the public API are in
NagataWB.exporters.export, atomic writing of every output in NagataWB.exporters.output."""
