# SPDX-License-Identifier: LGPL-2.1-or-later
"""What several exporters share: the patch order, the quadratic (QUAD8/TRI6) node set with
mid-edge nodes shared where neighbours agree, split points for per-point normals, and
fast fixed-layout text formatting."""
import datetime
import os

import numpy as np

from core import convert
from core.model import ContactModel
from NagataWB.errors import InputError

KIND_CODE = {"tri": 0, "quad": 1}
CORNERS = {"tri": 3, "quad": 4}
# mid-edge nodes in FE order (TRI6: 12, 23, 31; QUAD8: 12, 23, 34, 41) as corner pairs
MID_EDGES = {"tri": ((0, 1), (1, 2), (2, 0)), "quad": ((0, 1), (1, 2), (2, 3), (3, 0))}
# local coordinates of those mid-edges on the Nagata patch (tri: eta, zeta; quad: xi, eta)
MID_UV = {"tri": (np.array([0.5, 1.0, 0.5]), np.array([0.0, 0.5, 0.5])),
          "quad": (np.array([0.5, 1.0, 0.5, 0.0]), np.array([0.0, 0.5, 1.0, 0.5]))}

# Real numbers of the FE decks (Abaqus, CalculiX): 14 significant digits in at most 20
# characters, the field width both read (ccx cuts a number after 20 characters, Abaqus
# allows 20); the exponent must keep two digits, see fe_reals.
FE_REAL = "%.13e"
# largest node or element number of the FE decks (32-bit integers in Abaqus and ccx)
FE_MAX_ID = 2 ** 31 - 1


def fe_reals(values, what="value"):
    """values as floats that FE_REAL prints in 20 characters: magnitudes below 1e-99 (far
    below any length, normal or material constant) become 0, and a magnitude of 1e100 or
    more, or a non-finite value, is refused (it would need a three-digit exponent)."""
    v = np.array(values, dtype=float)
    if not np.all(np.isfinite(v)) or (v.size and np.abs(v).max() >= 1e100):
        raise InputError("FE export: %s %r cannot be written in 20 characters" % (what, float(np.abs(v).max())))
    v[np.abs(v) < 1e-99] = 0.0
    return v


def first_id(value, what):
    """A first node or element number: a positive integer (1 if None)."""
    if value is None:
        return 1
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError("%s must be a positive integer, got %r" % (what, value))
    return int(value)


def id_range(first, count, what, limit=FE_MAX_ID):
    """Numbers first .. first + count - 1, refused if the last exceeds limit."""
    if first + count - 1 > limit:
        raise InputError("%s: numbers %d to %d exceed the format's largest number %d"
                         % (what, first, first + count - 1, limit))
    return np.arange(count, dtype=np.int64) + first


def file_stamp():
    """The UTC time written into STEP/IGES headers: $SOURCE_DATE_EPOCH (seconds) when set,
    else the epoch, so that the same model always gives the same bytes (the file's own
    modification time says when it was written)."""
    try:
        seconds = int(os.environ.get("SOURCE_DATE_EPOCH", "0"))
    except ValueError:
        seconds = 0
    return datetime.datetime.fromtimestamp(seconds, datetime.timezone.utc)


class PatchOrder:
    """The patches of a model in native-JSON order (core.model.ContactModel.to_dict):
    by CAD face, triangles before quads within a face, then block order.  Position p in
    this order is patch number p + 1 in every export, and the order of the per-patch
    arrays a model may carry in model.extra."""

    def __init__(self, model: ContactModel):
        kinds, local, faces = [], [], []
        for kind in ContactModel.KINDS:
            n = len(model.blocks[kind]["conn"])
            kinds.append(np.full(n, KIND_CODE[kind]))
            local.append(np.arange(n))
            faces.append(model.blocks[kind]["face"])
        kinds, local, faces = (np.concatenate(a).astype(np.int64) for a in (kinds, local, faces))
        order = np.lexsort((local, kinds, faces))
        self.kind = kinds[order]
        self.local = local[order]
        self.face = faces[order]
        # position of each block patch in the global order
        self.position = {}
        for kind, code in KIND_CODE.items():
            sel = self.kind == code
            pos = np.empty(int(sel.sum()), dtype=np.int64)
            pos[self.local[sel]] = np.nonzero(sel)[0]
            self.position[kind] = pos

    def __len__(self):
        return len(self.kind)

    def runs(self):
        """Contiguous (start, stop, kind, face) runs of one kind and one face."""
        if len(self.kind) == 0:
            return []
        change = np.nonzero((np.diff(self.kind) != 0) | (np.diff(self.face) != 0))[0] + 1
        starts = np.concatenate([[0], change])
        stops = np.concatenate([change, [len(self.kind)]])
        names = {v: k for k, v in KIND_CODE.items()}
        return [(int(a), int(b), names[int(self.kind[a])], int(self.face[a])) for a, b in zip(starts, stops)]

    def faces(self):
        return np.unique(self.face)


def patch_nets(model):
    """(P, 3, 3, 3) Bezier nets in patch order, net[p, i, j] the pole of u^i v^j."""
    order = PatchOrder(model)
    nets = np.zeros((len(order), 3, 3, 3))
    for kind in ("tri", "quad"):
        sel = order.kind == (0 if kind == "tri" else 1)
        if not sel.any():
            continue
        p = model.patches(kind)
        net = convert.tri_to_tensor_net(p) if kind == "tri" else convert.quad_to_bezier_net(p)
        nets[sel] = net[order.local[sel]]
    return order, nets


def model_size(model):
    """Bounding-box diagonal (1 for an empty or single-point model): the scale of the
    relative tolerances."""
    if len(model.nodes) == 0:
        return 1.0
    d = float(np.linalg.norm(np.ptp(model.nodes, axis=0)))
    return d if d > 0 else 1.0


def cluster(keys, values, tol):
    """Ids (E,) that merge rows with equal integer keys (E, m) and values (E, 3) equal
    within tol (chained along the sorted order).  Returns (ids, number of clusters, first
    row of each cluster)."""
    keys = np.asarray(keys, dtype=np.int64).reshape(len(values), -1)
    values = np.asarray(values, dtype=float)
    if len(values) == 0:
        return np.zeros(0, dtype=np.int64), 0, np.zeros(0, dtype=np.int64)
    sort_keys = [values[:, 2], values[:, 1], values[:, 0]] + [keys[:, j] for j in range(keys.shape[1] - 1, -1, -1)]
    order = np.lexsort(sort_keys)
    k, v = keys[order], values[order]
    new = np.ones(len(order), dtype=bool)
    new[1:] = np.any(k[1:] != k[:-1], axis=1) | (np.abs(v[1:] - v[:-1]).max(axis=1) > tol)
    cid_sorted = np.cumsum(new) - 1
    ids = np.empty(len(order), dtype=np.int64)
    ids[order] = cid_sorted
    return ids, int(cid_sorted[-1]) + 1, order[new]


def mid_nodes(model, kind):
    """Exact mid-edge node positions (P, k, 3) of one kind: x(1/2) = (xi + xj)/2 - c/4."""
    p = model.patches(kind)
    k = CORNERS[kind]
    if len(p) == 0:
        return np.zeros((0, k, 3))
    full = convert.tri_to_tri6(p) if kind == "tri" else convert.quad_to_quad8(p)
    return full[:, k:]


class QuadraticMesh:
    """The model as TRI6/QUAD8 elements.  points: the model nodes, then the mid-edge nodes;
    conn[kind]: (P, 6) or (P, 8) 0-based point ids in FE order, block order of the model.
    A mid-edge node is shared by the patches on the same edge whose mid-points coincide
    within rel_tol times the model size (same edge, same c); otherwise each patch has its
    own (a crease edge whose sides were built from different normals)."""

    def __init__(self, model, rel_tol=1e-12):
        n = len(model.nodes)
        tol = rel_tol * model_size(model)
        keys, values, counts = [], [], {}
        for kind in ContactModel.KINDS:
            conn = model.blocks[kind]["conn"]
            m = mid_nodes(model, kind)
            pairs = np.array(MID_EDGES[kind])
            a, b = conn[:, pairs[:, 0]], conn[:, pairs[:, 1]]
            keys.append(np.stack([np.minimum(a, b), np.maximum(a, b)], axis=-1).reshape(-1, 2))
            values.append(m.reshape(-1, 3))
            counts[kind] = conn.shape
        keys = np.concatenate(keys) if keys else np.zeros((0, 2), dtype=np.int64)
        values = np.concatenate(values)
        ids, count, first = cluster(keys, values, tol)
        self.points = np.concatenate([model.nodes, values[first]])
        self.corner_count = n
        self.conn = {}
        start = 0
        for kind in ContactModel.KINDS:
            p, k = counts[kind]
            mids = (ids[start:start + p * k] + n).reshape(p, k)
            start += p * k
            self.conn[kind] = np.concatenate([model.blocks[kind]["conn"], mids], axis=1)


def format_rows(fmt, rows):
    """Text of many records with one %-format per record: (fmt * n) % flat values, in
    chunks, so no Python loop runs per record.  rows: (n, m) array; %d fields take
    integral floats or ints."""
    rows = np.asarray(rows)
    if rows.ndim == 1:
        rows = rows[:, None]
    out = []
    chunk = max(1, 200000 // max(1, rows.shape[1]))
    for s in range(0, len(rows), chunk):
        block = rows[s:s + chunk]
        out.append((fmt * len(block)) % tuple(block.ravel().tolist()))
    return "".join(out)


def format_mixed(fmt, columns):
    """Like format_rows for records mixing ints and floats, given as a list of columns
    (each (n,) or (n, m)); values keep their type (exact ints, floats for %r/%.17g)."""
    cols = [np.asarray(c) for c in columns]
    n = len(cols[0]) if cols else 0
    if n == 0:
        return ""
    table = np.concatenate([c.reshape(n, -1).astype(object) for c in cols], axis=1)
    out = []
    chunk = max(1, 200000 // table.shape[1])
    for s in range(0, n, chunk):
        block = table[s:s + chunk]
        out.append((fmt * len(block)) % tuple(block.ravel().tolist()))
    return "".join(out)
