# SPDX-License-Identifier: LGPL-2.1-or-later
"""The one evaluator every method of the benchmark is measured with.

    ev = Evaluator(shape)                    # the exact CAD faces (Part.Shape, file order)
    mesh = MeshSet(nodes, [Block(kind, data, face, corners), ...])
    figures = ev.evaluate(mesh)              # dict, see Evaluator.evaluate

Element kinds and their local coordinates (s, t) (triangles: s, t >= 0, s + t <= 1,
corners (0,0), (1,0), (0,1); quads: [0,1]^2, corners (0,0), (1,0), (1,1), (0,1)):
  tri3   flat facet, data (E, 3, 3) corner positions
  tri6   gmsh TRI6, data (E, 6, 3) in gmsh node order (corners, mid 01, 12, 20)
  quad9  gmsh QUAD9, data (E, 9, 3) (corners, mid 01, 12, 23, 30, centre)
  ntri / nquad  Nagata patches (core.nagata TriPatches / QuadPatches)

Sampling, the same for every method: a uniform grid of GRID intervals per element side
(FREEFORM_GRID on faces that are not recognised canonical, where each point is projected
through FreeCAD); positions and unit normals come from each element's own geometry.
Distance: |signed distance| from the exact face (core.surfaces when recognition finds a
canonical surface, else the FreeCAD projection foot point along the face normal).
Normal error: angle between the element normal and the exact face normal at the foot,
taken without orientation (min(a, 180 - a)) since the methods orient elements
differently; samples where a normal is zero (a Nagata patch singular at a cone apex or a
sphere pole, a zero-area facet, the exact normal at a cone apex) are left out of the
normal measures and counted.  Normal jump: for every mesh edge shared by exactly two
elements, the angle between the two elements' normals at GRID + 1 points along the edge, excluding
edges that lie on a CAD crease (exact normals of the two faces more than CREASE_DEG apart
at the edge middle): what a contact algorithm feels sliding across the edge.

Free-form faces (B-spline, Bezier) are projected with the pipeline's numpy Gauss-Newton
projection (NagataWB.verification.verify.FaceReference, about 1 us per point) and sampled on the same
GRID as every other face; other free-form surfaces go point by point through FreeCAD on
FREEFORM_GRID.  Where the part has a cone face that ends in its apex, the maximum normal
error and jump are also given away from the apex (samples farther than APEX_ZONE x the
part's diagonal from it), and for both maxima where they occur (face, point, distance
from the nearest apex): the exact normal turns through every direction around an apex,
so a mesh whose elements there span a wide angle shows a large normal error next to it.
"""
import math

import numpy as np

from core.nagata import QuadPatches, TriPatches

GRID = 6
FREEFORM_GRID = 3
CREASE_DEG = 1.0
CHUNK = 20000
DEGENERATE = 1e-8   # facet area below this fraction of its longest edge squared: no normal
APEX_ZONE = 0.01    # the neighbourhood of a cone apex, in part diagonals


class Block:
    def __init__(self, kind, data, face, corners):
        self.kind = kind
        self.data = data                       # array or a core.nagata patch set
        self.face = np.asarray(face, dtype=np.int64)
        self.corners = np.asarray(corners, dtype=np.int64)

    def __len__(self):
        return len(self.face)

    @property
    def is_tri(self):
        return self.kind in ("tri3", "tri6", "ntri")

    def subset(self, index):
        data = self.data.subset(index) if self.kind in ("ntri", "nquad") else self.data[index]
        return Block(self.kind, data, self.face[index], self.corners[index])


class MeshSet:
    def __init__(self, blocks):
        self.blocks = [b for b in blocks if len(b)]

    def element_count(self):
        return sum(len(b) for b in self.blocks)


# ------------------------------------------------------------------ element geometry

def _full(s, shape):
    return np.broadcast_to(s, shape)


def _tri6_basis(s, t):
    l0, l1, l2 = 1.0 - s - t, s, t
    N = [l0 * (2 * l0 - 1), l1 * (2 * l1 - 1), l2 * (2 * l2 - 1), 4 * l0 * l1, 4 * l1 * l2, 4 * l2 * l0]
    Ns = [-(4 * l0 - 1), 4 * l1 - 1, 0 * s, 4 * (l0 - l1), 4 * l2, -4 * l2]
    Nt = [-(4 * l0 - 1), 0 * s, 4 * l2 - 1, -4 * l1, 4 * l1, 4 * (l0 - l2)]
    return N, Ns, Nt


_Q9 = ((0, 0), (1, 0), (1, 1), (0, 1), (2, 0), (1, 2), (2, 1), (0, 2), (2, 2))  # (a(xi), b(eta))


def _quad9_basis(s, t):
    def one_d(x):
        return ([x * (x - 1) / 2, x * (x + 1) / 2, 1 - x * x], [x - 0.5, x + 0.5, -2 * x])
    xi, eta = 2 * s - 1, 2 * t - 1
    a, da = one_d(xi)
    b, db = one_d(eta)
    N = [a[i] * b[j] for i, j in _Q9]
    Ns = [2 * da[i] * b[j] for i, j in _Q9]   # d/ds = 2 d/dxi
    Nt = [2 * a[i] * db[j] for i, j in _Q9]
    return N, Ns, Nt


def _combine(data, N):
    # data (E, m, 3); N list of m arrays (E, K) -> (E, K, 3)
    return sum(N[i][..., None] * data[:, i, None, :] for i in range(len(N)))


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)   # zero stays zero


def evaluate(block, s, t):
    """Positions and unit normals (E, K, 3) of a block at local (s, t), each (E, K)."""
    E = len(block)
    s = np.ascontiguousarray(_full(s, (E, s.shape[-1])), dtype=float)
    t = np.ascontiguousarray(_full(t, s.shape), dtype=float)
    k = block.kind
    if k == "tri3":
        d = block.data
        x = d[:, 0, None] + s[..., None] * (d[:, 1] - d[:, 0])[:, None] + t[..., None] * (d[:, 2] - d[:, 0])[:, None]
        n = np.cross(d[:, 1] - d[:, 0], d[:, 2] - d[:, 0])
        # a zero-area facet (collinear corners) has no normal: zero, left out of the normal measures
        longest = np.max([np.sum((d[:, i] - d[:, j]) ** 2, axis=-1) for i, j in ((0, 1), (1, 2), (2, 0))], axis=0)
        n[np.linalg.norm(n, axis=-1) < DEGENERATE * longest] = 0.0
        return x, np.broadcast_to(_unit(n[:, None, :]), x.shape)
    if k in ("tri6", "quad9"):
        N, Ns, Nt = (_tri6_basis if k == "tri6" else _quad9_basis)(s, t)
        x = _combine(block.data, N)
        n = np.cross(_combine(block.data, Ns), _combine(block.data, Nt))
        return x, _unit(n)
    if k == "ntri":   # Nagata triangle: eta = s + t, zeta = t
        x, _, _, n = block.data.evaluate(s + t, t, derivatives=True)
        return x, n
    x, _, _, n = block.data.evaluate(s, t, derivatives=True)
    return x, n


def sample_grid(is_tri, n):
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    if is_tri:
        keep = i + j <= n
        i, j = i[keep], j[keep]
    return i / n, j / n


def edge_coords(is_tri, n):
    """Local (s, t), each (k, n + 1), of n + 1 points along each element edge, running
    from corner e to corner e + 1."""
    r = np.linspace(0.0, 1.0, n + 1)
    z, o = np.zeros_like(r), np.ones_like(r)
    if is_tri:
        return np.array([r, 1 - r, z]), np.array([z, r, 1 - r])
    return np.array([r, o, 1 - r, z]), np.array([z, r, o, 1 - r])


def _angle_unoriented(a, b):
    """Angle between unit vectors without orientation; NaN where either is zero (a
    singular point: a patch corner at a cone apex or sphere pole, a zero-area facet)."""
    c = np.abs(np.sum(a * b, axis=-1))
    ang = np.degrees(np.arccos(np.clip(c, 0.0, 1.0)))
    bad = (np.sum(a * a, axis=-1) < 0.25) | (np.sum(b * b, axis=-1) < 0.25)
    return np.where(bad, np.nan, ang)


# ------------------------------------------------------------------ exact references

class _CanonicalFace:
    freeform = False

    def __init__(self, surface, size):
        self.surface = surface
        self.size = size

    def distance_normal(self, x):
        n = self.surface.normal(x)
        if self.surface.kind == "cone":
            # the exact normal is undefined at the apex: zero there (left out, counted)
            n = np.where((self.surface.char_radius(x) < 1e-9 * self.size)[..., None], 0.0, n)
        return np.abs(self.surface.signed_distance(x)), n


class _FreeformFace:
    freeform = True

    def __init__(self, face):
        from NagataWB.verification.verify import FaceReference
        self.face = face
        self.reference = FaceReference(face)
        # the numpy path exists for B-spline and Bezier faces in pipelines whose
        # FaceReference offers foot(); otherwise FreeCAD answers point by point
        self.vectorised = bool(getattr(self.reference, "vectorised", False)) and \
            hasattr(self.reference, "foot")
        self.grid = GRID if self.vectorised else FREEFORM_GRID

    def distance_normal(self, x):
        pts = np.asarray(x, dtype=float).reshape(-1, 3)
        if self.vectorised:
            _, _, foot, nf, _ = self.reference.foot(pts)
            # no normal at a foot (a pole with no limit normal): zero, left out and counted
            nf = np.where(np.isfinite(nf), nf, 0.0)
            d = np.abs(np.einsum("ij,ij->i", pts - foot, nf))
            return d.reshape(x.shape[:-1]), nf.reshape(x.shape)
        import FreeCAD
        d = np.empty(len(pts))
        nf = np.empty((len(pts), 3))
        surf = self.face.Surface
        for k, p in enumerate(pts):
            v = FreeCAD.Vector(*p)
            u, w = surf.parameter(v)
            foot = surf.value(u, w)
            nn = self.face.normalAt(u, w)
            nf[k] = (nn.x, nn.y, nn.z)
            d[k] = abs((v - foot).dot(nn))
        return d.reshape(x.shape[:-1]), nf.reshape(x.shape)


def cone_apexes(shape, faces):
    """Apex points (A, 3) of the recognised cone faces whose boundary reaches the apex."""
    size = shape.BoundBox.DiagonalLength
    out = []
    for i, ref in faces.items():
        if ref.freeform or ref.surface.kind != "cone" or math.tan(ref.surface.semi_angle) == 0:
            continue
        c = ref.surface
        apex = c.center - c.radius / math.tan(c.semi_angle) * c.axis
        corners = np.array([tuple(v.Point) for v in shape.Faces[i - 1].Vertexes])
        if len(corners) and np.min(np.linalg.norm(corners - apex, axis=1)) <= 1e-6 * size:
            if not any(np.linalg.norm(apex - a) <= 1e-6 * size for a in out):
                out.append(apex)
    return np.array(out).reshape(-1, 3)


class Evaluator:
    def __init__(self, shape):
        from NagataWB.cadinput.recognize import recognize
        self.shape = shape
        self.size = shape.BoundBox.DiagonalLength
        self.faces = {}
        for i, face in enumerate(shape.Faces, start=1):
            info = recognize(face)
            self.faces[i] = (_CanonicalFace(info.surface, self.size)
                             if info.surface is not None else _FreeformFace(face))
        self.kinds = {i: ("freeform" if f.freeform else f.surface.kind) for i, f in self.faces.items()}
        self.apexes = cone_apexes(shape, self.faces)
        # free-form faces measured point by point through FreeCAD (slow, coarser grid)
        self.pointwise_faces = [i for i, f in self.faces.items() if f.freeform and not f.vectorised]

    def _apex_distance(self, x):
        """Distance (...) of points x (..., 3) from the nearest apex; inf without apexes."""
        if not len(self.apexes):
            return np.full(x.shape[:-1], np.inf)
        return np.min(np.linalg.norm(x[..., None, :] - self.apexes, axis=-1), axis=-1)

    def _face_samples(self, block, face_id, acc):
        ref = self.faces[face_id]
        n = ref.grid if ref.freeform else GRID
        s, t = sample_grid(block.is_tri, n)
        zone = APEX_ZONE * self.size
        for lo in range(0, len(block), CHUNK):
            sub = block.subset(np.arange(lo, min(lo + CHUNK, len(block))))
            x, nm = evaluate(sub, s, t)
            d, ne = ref.distance_normal(x)
            ang = _angle_unoriented(nm, ne)
            singular = np.isnan(ang)
            acc["singular"] += int(singular.sum())
            kd = np.unravel_index(int(np.argmax(np.nan_to_num(d, nan=-1.0))), d.shape)
            if d[kd] >= 0 and (d[kd] > acc["d_max"] or acc["d_at"] is None):
                acc["d_max"] = max(acc["d_max"], float(d[kd]))
                acc["d_at"] = (face_id, x[kd])
            acc["d_sum"] += float(np.nansum(d))
            acc["count"] += d.size
            if singular.all():
                continue
            a = np.nan_to_num(ang, nan=-1.0)
            k = np.unravel_index(int(np.argmax(a)), a.shape)
            if a[k] > acc["n_max"]:
                acc["n_max"] = float(a[k])
                acc["n_at"] = (face_id, x[k])
            far = self._apex_distance(x) > zone
            if far.any():
                acc["n_off"] = max(acc["n_off"], float(a[far].max()))

    def evaluate(self, mesh):
        """{elements, samples, max_distance, mean_distance, max_normal_deg, max_jump_deg,
        jump_edges, crease_edges, singular_samples, max_distance_at, max_normal_at, max_jump_at,
        per_face: {face: {max_distance, max_normal_deg}}}; with cone apexes on the part
        also max_normal_deg_off_apex and max_jump_deg_off_apex."""
        per_face = {}
        total = {"d_max": 0.0, "n_max": 0.0, "n_off": 0.0, "d_sum": 0.0, "count": 0,
                 "singular": 0, "n_at": None, "d_at": None}
        for b in mesh.blocks:
            for f in np.unique(b.face):
                sel = np.flatnonzero(b.face == f)
                acc = {"d_max": 0.0, "n_max": 0.0, "n_off": 0.0, "d_sum": 0.0, "count": 0,
                       "singular": 0, "n_at": None, "d_at": None}
                self._face_samples(b.subset(sel), int(f), acc)
                rec = per_face.setdefault(int(f), {"max_distance": 0.0, "max_normal_deg": 0.0})
                rec["max_distance"] = max(rec["max_distance"], acc["d_max"])
                rec["max_normal_deg"] = max(rec["max_normal_deg"], acc["n_max"])
                if acc["d_at"] is not None and (total["d_at"] is None or acc["d_max"] > total["d_max"]):
                    total["d_at"] = acc["d_at"]
                for k in ("d_max", "n_off"):
                    total[k] = max(total[k], acc[k])
                if acc["n_at"] is not None and (total["n_at"] is None or acc["n_max"] > total["n_max"]):
                    total["n_max"], total["n_at"] = acc["n_max"], acc["n_at"]
                for k in ("d_sum", "count", "singular"):
                    total[k] += acc[k]
        jump, n_edges, n_crease, jump_at, jump_off = self._jumps(mesh)
        out = {"elements": mesh.element_count(), "samples": total["count"],
               "max_distance": total["d_max"],
               "mean_distance": total["d_sum"] / total["count"] if total["count"] else float("nan"),
               "max_normal_deg": total["n_max"], "max_jump_deg": jump, "jump_edges": n_edges,
               "crease_edges": n_crease, "singular_samples": total["singular"],
               "max_distance_at": self._where(*total["d_at"]) if total["d_at"] is not None else None,
               "max_normal_at": self._where(*total["n_at"]) if total["n_at"] is not None else None,
               "max_jump_at": self._where(*jump_at) if jump_at is not None else None,
               "per_face": per_face}
        if len(self.apexes):
            out["max_normal_deg_off_apex"] = total["n_off"]
            out["max_jump_deg_off_apex"] = jump_off
        return out

    def _where(self, face, point):
        d = float(self._apex_distance(np.asarray(point, dtype=float)))
        return {"face": int(face), "point": [float(c) for c in point],
                "apex_distance": d if math.isfinite(d) else None}

    def _jumps(self, mesh):
        """Largest normal jump over interior edges off CAD creases: (jump, edges, crease
        edges, (face, point) of the largest jump or None, largest jump away from apexes)."""
        n = GRID
        keys, owners, sides, flips = [], [], [], []
        for bi, b in enumerate(mesh.blocks):
            k = b.corners.shape[1]
            a = b.corners
            c = np.roll(b.corners, -1, axis=1)
            lo, hi = np.minimum(a, c), np.maximum(a, c)
            keys.append(np.stack([lo, hi], axis=-1).reshape(-1, 2))
            owners.append(np.stack([np.full(len(b) * k, bi), np.repeat(np.arange(len(b)), k)], axis=1))
            sides.append(np.tile(np.arange(k), len(b)))
            flips.append((a > c).ravel())
        if not keys:
            return 0.0, 0, 0, None, 0.0
        keys = np.vstack(keys)
        owners, sides, flips = np.vstack(owners), np.concatenate(sides), np.concatenate(flips)
        order = np.lexsort((keys[:, 1], keys[:, 0]))
        ks = keys[order]
        same = np.all(ks[1:] == ks[:-1], axis=1)
        # an edge is interior when exactly two elements share it
        start = np.flatnonzero(np.concatenate([[True], ~same]))
        counts = np.diff(np.concatenate([start, [len(ks)]]))
        pair_start = start[counts == 2]
        first, second = order[pair_start], order[pair_start + 1]
        if len(first) == 0:
            return 0.0, 0, 0, None, 0.0
        normals = []
        points = []
        line = np.empty((len(first), n + 1, 3))   # the edge points, seen from the first side
        for idx in (first, second):
            nrm = np.empty((len(idx), n + 1, 3))
            pts = np.empty((len(idx), 3))
            for bi, b in enumerate(mesh.blocks):
                m = np.flatnonzero(owners[idx, 0] == bi)
                if not len(m):
                    continue
                es, et = edge_coords(b.is_tri, n)
                side = sides[idx[m]]
                s, t = es[side].copy(), et[side].copy()
                # run every edge from its lower to its higher node number
                rev = flips[idx[m]]
                s[rev], t[rev] = s[rev][:, ::-1], t[rev][:, ::-1]
                for lo in range(0, len(m), CHUNK):
                    part = m[lo:lo + CHUNK]
                    sub = b.subset(owners[idx[part], 1])
                    x, nm = evaluate(sub, s[lo:lo + CHUNK], t[lo:lo + CHUNK])
                    nrm[part] = nm
                    pts[part] = x[:, n // 2]
                    if idx is first:
                        line[part] = x
            normals.append(nrm)
            points.append(pts)
        face1 = self._face_of(mesh, owners[first])
        face2 = self._face_of(mesh, owners[second])
        with np.errstate(invalid="ignore"):
            ang = _angle_unoriented(normals[0], normals[1])
        jump = np.where(np.isnan(ang).all(axis=1), 0.0, np.nan_to_num(ang, nan=-1.0).max(axis=1))
        smooth = np.ones(len(first), dtype=bool)
        across = np.flatnonzero(face1 != face2)
        if len(across):
            exact = np.empty((2, len(across), 3))
            for side, faces in ((0, face1), (1, face2)):
                for f in np.unique(faces[across]):
                    m = np.flatnonzero(faces[across] == f)
                    _, nf = self.faces[int(f)].distance_normal(points[side][across[m]])
                    exact[side, m] = nf
            cosang = np.clip(np.sum(_unit(exact[0]) * _unit(exact[1]), axis=-1), -1.0, 1.0)
            smooth[across] = np.degrees(np.arccos(cosang)) <= CREASE_DEG
        kept = np.flatnonzero(smooth)
        if not len(kept):
            return 0.0, int(smooth.sum()), int((~smooth).sum()), None, 0.0
        a = np.nan_to_num(ang[kept], nan=-1.0)
        e, k = np.unravel_index(int(np.argmax(a)), a.shape)
        at = (int(face1[kept[e]]), line[kept[e], k]) if a[e, k] >= 0 else None
        far = self._apex_distance(line[kept]) > APEX_ZONE * self.size
        off = float(a[far].max()) if far.any() else 0.0
        return (float(jump[kept].max()), int(smooth.sum()), int((~smooth).sum()), at,
                max(off, 0.0))

    @staticmethod
    def _face_of(mesh, owner_rows):
        out = np.empty(len(owner_rows), dtype=np.int64)
        for bi, b in enumerate(mesh.blocks):
            m = owner_rows[:, 0] == bi
            out[m] = b.face[owner_rows[m, 1]]
        return out


# ------------------------------------------------------------------ readers per method

def merged_ids(nodes, size):
    """Node ids after merging coincident points (per-face tessellations repeat the nodes
    of the shared edges)."""
    q = np.round(np.asarray(nodes) / (1e-7 * size)).astype(np.int64)
    _, inv = np.unique(q, axis=0, return_inverse=True)
    return inv.ravel()


def facets_mesh(npz, size):
    nodes = npz["nodes"]
    ids = merged_ids(nodes, size)
    conn = npz["tri3"]
    return MeshSet([Block("tri3", nodes[conn], npz["tri3_face"], ids[conn])])


def gmsh_face_map(surfaces, shape):
    """gmsh surface tag -> 1-based FreeCAD face, matched by area and centre of mass."""
    size = shape.BoundBox.DiagonalLength
    faces = [(f.Area, np.array([f.CenterOfMass.x, f.CenterOfMass.y, f.CenterOfMass.z]))
             for f in shape.Faces]
    out = {}
    for tag, area, cx, cy, cz in surfaces:
        com = np.array([cx, cy, cz])
        cost = [abs(a - area) / max(a, area, 1e-300) + np.linalg.norm(c - com) / size for a, c in faces]
        best = int(np.argmin(cost))
        if cost[best] > 1e-3:
            raise ValueError("gmsh surface %d matches no FreeCAD face (best cost %.3g)" % (tag, cost[best]))
        out[int(tag)] = best + 1
    return out


def gmsh_mesh(npz, shape):
    fmap = gmsh_face_map(npz["surfaces"], shape)
    nodes = npz["nodes"]
    blocks = []
    for kind, k in (("tri6", 3), ("quad9", 4)):
        if kind in npz:
            conn = npz[kind]
            face = np.array([fmap[int(t)] for t in npz[kind + "_gmsh_surface"]], dtype=np.int64)
            blocks.append(Block(kind, nodes[conn], face, conn[:, :k]))
    return MeshSet(blocks)


def nagata_mesh(model):
    blocks = []
    for kind, name in (("tri", "ntri"), ("quad", "nquad")):
        b = model.blocks[kind]
        if len(b["conn"]):
            cls = TriPatches if kind == "tri" else QuadPatches
            patches = cls(model.nodes[b["conn"]], b["c"], b["normals"])
            blocks.append(Block(name, patches, b["face"], b["conn"]))
    return MeshSet(blocks)


def machine_info():
    import platform
    import subprocess
    info = {"python": platform.python_version(), "numpy": np.__version__,
            "platform": platform.platform(), "cores": __import__("os").cpu_count()}
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        with open("/proc/meminfo") as fh:
            info["memory_gb"] = round(int(fh.readline().split()[1]) / 2**20, 1)
    except (OSError, ValueError, IndexError):
        pass
    try:
        import FreeCAD
        info["freecad"] = ".".join(FreeCAD.Version()[:3])
    except ImportError:
        pass
    try:
        out = subprocess.run(["/usr/bin/python3", "-c", "import gmsh; print(gmsh.__version__)"],
                             capture_output=True, text=True, timeout=60)
        info["gmsh"] = out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return info


def finite(x):
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)
