# SPDX-License-Identifier: LGPL-2.1-or-later
"""VTK XML UnstructuredGrid (.vtu) for ParaView: quadratic triangles (VTK 22) and
quadratic quads (VTK 23) that are exactly the Nagata patches, with point normals, the CAD
face and patch number per cell, and per-cell error fields.

Points are split where the normals split: a node gets one point per distinct corner normal
(sharp CAD edges keep one per face), and a mid-edge point is shared only by patches that
share both end points and the mid-edge position.  Data arrays are base64 binary with
UInt64 headers (format="binary"), no compression."""
import base64

import numpy as np

from core.model import ContactModel

from NagataWB.errors import InputError

from NagataWB.exporters.common import (CORNERS, MID_EDGES, MID_UV, PatchOrder, cluster, mid_nodes, model_size)

VTK_TYPE = {"tri": 22, "quad": 23}
# per-patch arrays a model may carry in model.extra (native-JSON patch order)
PATCH_FIELDS = ("patch_max_radial_percent", "patch_max_normal_deg", "patch_max_distance")
# face-level maxima in faces[i]["measured"], used when no per-patch array is given
FACE_FIELDS = ("max_radial_percent", "max_normal_deg", "max_distance")

_VTK_NAME = {np.dtype(np.float64): "Float64", np.dtype(np.int64): "Int64",
             np.dtype(np.int32): "Int32", np.dtype(np.uint8): "UInt8"}


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def split_points(model, rel_tol=1e-12):
    """Points, point normals and (per kind) cell connectivity in VTK order (corners,
    then mid-edge nodes 12, 23, 3(4)1), block order of the model."""
    size = model_size(model)
    corner_keys, corner_normals = [], []
    for kind in ContactModel.KINDS:
        b = model.blocks[kind]
        corner_keys.append(b["conn"].reshape(-1, 1))
        corner_normals.append(b["normals"].reshape(-1, 3))
    ck = np.concatenate(corner_keys)
    cn = np.concatenate(corner_normals)
    cid, ncorner, cfirst = cluster(ck, cn, rel_tol)
    points = [model.nodes[ck[cfirst, 0]]]
    normals = [cn[cfirst]]

    mid_keys, mid_pos, mid_nrm, shapes = [], [], [], {}
    start = 0
    for kind in ContactModel.KINDS:
        conn = model.blocks[kind]["conn"]
        p, k = conn.shape
        corner_ids = cid[start:start + p * k].reshape(p, k)
        start += p * k
        pairs = np.array(MID_EDGES[kind])
        a, b = corner_ids[:, pairs[:, 0]], corner_ids[:, pairs[:, 1]]
        mid_keys.append(np.stack([np.minimum(a, b), np.maximum(a, b)], axis=-1).reshape(-1, 2))
        mid_pos.append(mid_nodes(model, kind).reshape(-1, 3))
        patches = model.patches(kind)
        if p:
            u, v = MID_UV[kind]
            _, _, _, n = patches.evaluate(u, v, derivatives=True)
            # a singular patch point has no normal: use the mean of the end normals there
            ends = _unit(model.blocks[kind]["normals"][:, pairs[:, 0]] + model.blocks[kind]["normals"][:, pairs[:, 1]])
            bad = np.linalg.norm(n, axis=-1) == 0
            n[bad] = ends[bad]
        else:
            n = np.zeros((0, k, 3))
        mid_nrm.append(n.reshape(-1, 3))
        shapes[kind] = (p, k, corner_ids)
    mk, mp, mn = np.concatenate(mid_keys), np.concatenate(mid_pos), np.concatenate(mid_nrm)
    mid, nmid, mfirst = cluster(mk, mp, rel_tol * size)
    # shared mid-edge point: normalised mean of the patch normals there
    msum = np.zeros((nmid, 3))
    np.add.at(msum, mid, mn)
    points.append(mp[mfirst])
    normals.append(_unit(msum))
    conn = {}
    start = 0
    for kind in ContactModel.KINDS:
        p, k, corner_ids = shapes[kind]
        mids = mid[start:start + p * k].reshape(p, k) + ncorner
        start += p * k
        conn[kind] = np.concatenate([corner_ids, mids], axis=1)
    return np.concatenate(points), np.concatenate(normals), conn


def cell_fields(model, order):
    """{name: (P,) float array} of the error fields, in patch order; per-patch arrays from
    model.extra when present, else the face maxima from faces[...]["measured"]."""
    out = {}
    n = len(order)
    for name in PATCH_FIELDS:
        if name in model.extra and model.extra[name] is not None:
            arr = np.array([np.nan if v is None else v for v in model.extra[name]], dtype=float)
            if arr.shape != (n,):
                raise InputError("VTU export: model.extra[%r] has %d values for %d patches"
                                 % (name, arr.size, n))
            out[name] = arr
    by_face = {f.get("index"): (f.get("measured") or {}) for f in model.faces}
    for name in FACE_FIELDS:
        if "patch_" + name in out:
            continue
        values = {}
        for idx, meas in by_face.items():
            v = meas.get(name)
            values[idx] = np.nan if v is None else float(v)
        if not any(np.isfinite(v) for v in values.values()):
            continue
        out["face_" + name] = np.array([values.get(int(f), np.nan) for f in order.face])
    return out


def _data_array(name, arr, ncomp=1):
    arr = np.ascontiguousarray(arr)
    raw = arr.astype(arr.dtype.newbyteorder("<"), copy=False).tobytes()
    payload = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    comp = ' NumberOfComponents="%d"' % ncomp if ncomp > 1 else ""
    return ('<DataArray type="%s" Name="%s"%s format="binary">\n%s\n</DataArray>\n'
            % (_VTK_NAME[arr.dtype], name, comp, payload))


def to_text(model):
    order = PatchOrder(model)
    points, normals, conn = split_points(model)
    cells, types, offsets = [], [], []
    for start, stop, kind, f in order.runs():
        c = conn[kind][order.local[start:stop]]
        cells.append(c.ravel())
        types.append(np.full(len(c), VTK_TYPE[kind], dtype=np.uint8))
        offsets.append(np.full(len(c), 2 * CORNERS[kind]))
    cells = np.concatenate(cells) if cells else np.zeros(0, dtype=np.int64)
    types = np.concatenate(types) if types else np.zeros(0, dtype=np.uint8)
    offsets = np.cumsum(np.concatenate(offsets)) if offsets else np.zeros(0, dtype=np.int64)
    parts = ['<?xml version="1.0"?>\n',
             '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n',
             '<UnstructuredGrid>\n',
             '<Piece NumberOfPoints="%d" NumberOfCells="%d">\n' % (len(points), len(order)),
             '<PointData Normals="Normals">\n', _data_array("Normals", normals, 3), '</PointData>\n',
             '<CellData Scalars="face">\n',
             _data_array("face", order.face.astype(np.int32)),
             _data_array("patch", (np.arange(len(order)) + 1).astype(np.int64))]
    for name, arr in cell_fields(model, order).items():
        parts.append(_data_array(name, arr.astype(np.float64)))
    parts += ['</CellData>\n',
              '<Points>\n', _data_array("Points", points, 3), '</Points>\n',
              '<Cells>\n', _data_array("connectivity", cells.astype(np.int64)),
              _data_array("offsets", offsets.astype(np.int64)),
              _data_array("types", types), '</Cells>\n',
              '</Piece>\n</UnstructuredGrid>\n</VTKFile>\n']
    return "".join(parts)
