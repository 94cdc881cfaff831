# SPDX-License-Identifier: LGPL-2.1-or-later
"""A CAD face evaluated at many (u, v) at once: face.valueAt and face.normalAt.

Those are one OpenCASCADE call per point (about 10 us each, and a conversion per call):
on the 1 018 faces of pyocc_11752.stp the mesher made 640 000 of each. Planes and
cylinders, most faces of machined parts, have exact closed forms in OCC's own
parametrisation, which a few calls fix (a plane is affine in (u, v); a cylinder is
C + R (cos u X + sin u Y) + v Z); every other surface is evaluated point by point.
"""
import math

import numpy as np


def _vec(p):
    return np.array((p.x, p.y, p.z), float)


def _kind(face):
    return type(face.Surface).__name__


def _cylinder_frame(face):
    """(C, RX, RY, Z) with face.valueAt(u, v) = C + cos u RX + sin u RY + v Z."""
    p0 = _vec(face.valueAt(0.0, 0.0))
    p90 = _vec(face.valueAt(0.5 * math.pi, 0.0))
    p180 = _vec(face.valueAt(math.pi, 0.0))
    centre = 0.5 * (p0 + p180)
    return centre, p0 - centre, p90 - centre, _vec(face.valueAt(0.0, 1.0)) - p0


def values(face, uv):
    """(n, 3) face.valueAt at each row of uv (n, 2)."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    if not len(uv):
        return np.zeros((0, 3))
    kind = _kind(face)
    if kind == "Plane":
        p0 = _vec(face.valueAt(0.0, 0.0))
        pu = _vec(face.valueAt(1.0, 0.0)) - p0
        pv = _vec(face.valueAt(0.0, 1.0)) - p0
        return p0 + uv[:, :1] * pu + uv[:, 1:] * pv
    if kind == "Cylinder":
        centre, rx, ry, z = _cylinder_frame(face)
        return (centre + np.cos(uv[:, :1]) * rx + np.sin(uv[:, :1]) * ry + uv[:, 1:] * z)
    return np.array([tuple(face.valueAt(float(u), float(v))) for u, v in uv]).reshape(-1, 3)


def normals(face, uv, undefined=None):
    """(n, 3) face.normalAt (the face's orientation) at each row of uv (n, 2); where OCC
    defines none, `undefined(u, v)` if given, else zeros."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    if not len(uv):
        return np.zeros((0, 3))
    kind = _kind(face)
    if kind == "Plane":
        return np.broadcast_to(_vec(face.normalAt(0.0, 0.0)), (len(uv), 3)).copy()
    if kind == "Cylinder":
        _, rx, ry, _ = _cylinder_frame(face)
        radial = (np.cos(uv[:, :1]) * rx + np.sin(uv[:, :1]) * ry) / np.linalg.norm(rx)
        # the face's side: outward or inward, as OCC's normal at one point says
        sign = 1.0 if _vec(face.normalAt(0.0, 0.0)).dot(rx) > 0 else -1.0
        return sign * radial
    out = np.zeros((len(uv), 3))
    for k, (u, v) in enumerate(uv.tolist()):
        try:
            out[k] = _vec(face.normalAt(u, v))
        except Exception:     # OCC has no normal there (a pole)
            if undefined is not None:
                out[k] = undefined(u, v)
    return out
