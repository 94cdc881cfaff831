# SPDX-License-Identifier: LGPL-2.1-or-later
"""Checks of a converted model as an independent evaluator makes them: from the native
JSON (core.model) and the input shape, not from the pipeline's own figures.  Shared by
tests/reliability/test_random_models.py and tests/integration/test_degenerate.py."""
import json

import numpy as np

from core.errors import measure
from core.model import dumps, loads
from core.nagata import QUAD_EDGES, TRI_EDGES

SLACK = 1e-6            # relative slack on a tolerance (rounding of the two searches)
OUTSIDE_SAMPLES = 150   # patch centres tried for outward normals
# finer re-measure than the pipeline's: canonical and numpy free-form faces, and free-form
# faces evaluated through FreeCAD one point at a time (slow: a smaller search)
FINE_SEARCH = {"grid": 12, "starts": 6}
FREECAD_PATH_SEARCH = {"grid": 8, "iterations": 8, "starts": 2}


def reject_nan(token):
    raise ValueError("non-finite number %s in the native JSON" % token)


def native_model(result):
    """The model as a reader of the file gets it: dumped, NaN/Infinity refused, loaded."""
    text = dumps(result.model)
    json.loads(text, parse_constant=reject_nan)
    model = loads(text)
    assert np.isfinite(model.nodes).all()
    for kind in model.KINDS:
        b = model.blocks[kind]
        assert np.isfinite(b["c"]).all() and np.isfinite(b["normals"]).all()
    return model


def edge_curves(model):
    """{(a, b) sorted node pair: [c vectors of the patches using it]} over all patches."""
    return {k: [u[0] for u in v] for k, v in edge_uses(model).items()}


def edge_uses(model):
    """{(a, b) sorted node pair: [(c, +1 if the patch's corner cycle runs a -> b else -1,
    face)]}; the collapsed side of an apex quad [P, B, C, P] is a point, not an edge, and
    is left out.  (c does not depend on the direction: the curve of (i, j, c) run
    backwards is the curve of (j, i, c).)"""
    uses = {}
    for kind, pairs in (("tri", TRI_EDGES), ("quad", QUAD_EDGES)):
        b = model.blocks[kind]
        k = len(pairs)
        for p in range(len(b["conn"])):
            for e, (i, j) in enumerate(pairs):
                a, z = int(b["conn"][p, i]), int(b["conn"][p, j])
                if a == z:
                    continue
                if j != (i + 1) % k:            # (0, 2) of a triangle runs 2 -> 0 in its cycle
                    a, z = z, a
                uses.setdefault((min(a, z), max(a, z)), []).append(
                    (b["c"][p, e], 1 if a < z else -1, int(b["face"][p])))
    return uses


def centres(model, rng, samples=OUTSIDE_SAMPLES):
    """(points, unit normals) at the centres of up to `samples` random patches."""
    pts, nrm = [], []
    for kind, (u, v) in (("tri", (2.0 / 3.0, 1.0 / 3.0)), ("quad", (0.5, 0.5))):
        patches = model.patches(kind)
        if len(patches) == 0:
            continue
        _, _, _, n = patches.evaluate(np.array([u]), np.array([v]), derivatives=True)
        x = patches.evaluate(np.array([u]), np.array([v]))
        pts.append(x[:, 0])
        nrm.append(n[:, 0])
    pts, nrm = np.concatenate(pts), np.concatenate(nrm)
    pick = rng.choice(len(pts), size=min(samples, len(pts)), replace=False)
    return pts[pick], nrm[pick]


def check_watertight(model, size, closed):
    """Shared mesh edges have one curve (gap < 1e-9 of the size) and are run in opposite
    directions by their two patches (one orientation); closed: every edge is used twice.
    Returns the mesh edges used once, {(a, b): face}."""
    uses = edge_uses(model)
    counts = np.array([len(v) for v in uses.values()])
    assert (counts <= 2).all(), "mesh edges used %s times" % sorted(set(counts.tolist()))
    if closed:
        assert (counts == 2).all(), "mesh edges used %s times on a closed shell" % sorted(
            set(counts.tolist()))
    twice = [v for v in uses.values() if len(v) == 2]
    if twice:
        worst = max(float(np.abs(a[0] - b[0]).max()) for a, b in twice) / 4.0
        assert worst < 1e-9 * size, "gap %.3g between the curves of a shared edge" % worst
        against = sum(1 for a, b in twice if a[1] == b[1])
        assert against == 0, "%d shared mesh edges run the same way in both patches" % against
    return {k: v[0][2] for k, v in uses.items() if len(v) == 1}


def check_free_edges(model, shape, once, tol):
    """Mesh edges used once lie on a CAD edge of their own face and on no other face's
    boundary within tol (the sewing tolerance): there the faces should have shared nodes."""
    import FreeCAD
    import Part
    faces = shape.Faces
    bounds = [Part.Compound(f.Edges) for f in faces]
    size = shape.BoundBox.DiagonalLength
    for (a, b), face in once.items():
        p = FreeCAD.Vector(*(0.5 * (model.nodes[a] + model.nodes[b])))
        v = Part.Vertex(p)
        own = bounds[face - 1].distToShape(v)[0]
        # the midpoint of a chord: off its CAD edge by at most the chord's sagitta
        chord = float(np.linalg.norm(model.nodes[a] - model.nodes[b]))
        assert own < max(1e-6 * size, 0.05 * chord), \
            "mesh edge %s-%s used once is not on a CAD edge of face %d (%.3g off)" % (a, b, face, own)
        for g, other in enumerate(bounds, start=1):
            if g != face and other.distToShape(v)[0] < tol:
                raise AssertionError("mesh edge %s-%s of face %d is open although face %d's "
                                     "boundary is within the sewing tolerance" % (a, b, face, g))


def check_corner_normals(model, limit_deg=30.0):
    """Each patch's own normal just inside its corners agrees with the stored corner
    normal (same side, within limit_deg); returns the largest angle."""
    from core.surfaces import angle_deg
    worst = 0.0
    corners = {"tri": (np.array([0.0, 1.0, 1.0]), np.array([0.0, 0.0, 1.0]), (2 / 3, 1 / 3)),
               "quad": (np.array([0.0, 1.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 1.0]), (0.5, 0.5))}
    for kind in model.KINDS:
        p = model.patches(kind)
        if len(p) == 0:
            continue
        u, v, (mu, mv) = corners[kind]
        # 2 % towards the centre: a collapsed (pole) corner has no normal itself
        _, _, _, n = p.evaluate(0.98 * u + 0.02 * mu, 0.98 * v + 0.02 * mv, derivatives=True)
        ang = angle_deg(n, p.normals)
        assert np.isfinite(ang).all(), "%s patch normal undefined near a corner" % kind
        bad = np.argwhere(ang > limit_deg)
        assert len(bad) == 0, "%d %s corners whose patch normal is %.3g deg off the stored one" % (
            len(bad), kind, float(ang.max()))
        worst = max(worst, float(ang.max()))
    return worst


def check_outward(model, solid, rng):
    """A step along the normal at random patch centres leaves the solid, one against it
    enters it (normals point out of the material)."""
    import FreeCAD
    size = solid.BoundBox.DiagonalLength
    x, n = centres(model, rng)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    eps = 1e-3 * size
    inside = lambda p: solid.isInside(FreeCAD.Vector(*p), 1e-9 * size, True)  # noqa: E731
    out_bad = [i for i in range(len(x)) if inside(x[i] + eps * n[i])]
    in_bad = [i for i in range(len(x)) if not inside(x[i] - eps * n[i])]
    assert out_bad == [] and in_bad == [], (len(out_bad), len(in_bad), len(x))


def check_node_normals(model, shape, flipped, samples=40, limit_deg=1e-3, face_limits=None):
    """Stored corner normals are the CAD face's normal at the node (OpenCASCADE projects
    the node and gives face.normalAt), on up to `samples` corners per face; flipped: the
    faces whose patches face the other way; face_limits {face: degrees}: a larger limit
    for those faces.  Corners where OCC has no normal (an apex) are skipped.  Returns the
    largest angle."""
    import FreeCAD
    from core.surfaces import angle_deg
    worst = 0.0
    for kind in model.KINDS:
        b = model.blocks[kind]
        for index in np.unique(b["face"]):
            face = shape.Faces[int(index) - 1]
            rows = np.flatnonzero(b["face"] == index)
            pick = rows[np.linspace(0, len(rows) - 1, min(samples, len(rows))).astype(int)]
            sign = -1.0 if int(index) in flipped else 1.0
            for p in pick:
                k = int(p) % b["conn"].shape[1]
                node = b["conn"][p, k]
                if kind == "quad" and b["conn"][p, 0] == b["conn"][p, 3] and k in (0, 3):
                    continue           # the collapsed corner of [P, B, C, P]: each ruling's own normal
                u, v = face.Surface.parameter(FreeCAD.Vector(*model.nodes[node]))
                try:
                    nn = face.normalAt(u, v)
                except Exception:      # no normal at an apex
                    continue
                if nn.Length < 0.5:
                    continue
                ang = float(angle_deg(b["normals"][p, k], sign * np.array(tuple(nn))))
                limit = (face_limits or {}).get(int(index), limit_deg)
                assert ang < limit, "face %d node %d: stored normal %.3g deg off the CAD " \
                    "normal" % (index, node, ang)
                worst = max(worst, ang)
    return worst


def patch_area(model, face):
    """Area of one face's patches (tensor Gauss rule on quads; on triangles the same
    rule through the square-to-triangle map u = s, v = s t, Jacobian s)."""
    g, w = np.polynomial.legendre.leggauss(6)
    g, w = 0.5 * (g + 1.0), 0.5 * w
    s, t = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    ws = np.outer(w, w).ravel()
    total = 0.0
    for kind in model.KINDS:
        p = model.patches(kind, face)
        if len(p) == 0:
            continue
        u, v, jac = (s, s * t, ws * s) if kind == "tri" else (s, t, ws)
        _, xu, xv, _ = p.evaluate(u, v, derivatives=True)
        total += float((np.linalg.norm(np.cross(xu, xv), axis=2) * jac).sum())
    return total


def remeasure(model, face_shape, index, info, flip, tol_keys):
    """A face's worst measures recomputed with a finer search than the pipeline's:
    canonical faces against the recognised surface, free-form faces against the CAD face.
    Returns {max_radial_percent, max_normal_deg, max_distance}."""
    from NagataWB.pipeline import _reference_surface
    from NagataWB.verification.verify import FaceReference
    if info.surface is not None:
        ref, search = _reference_surface(info, flip), FINE_SEARCH
    else:
        ref = FaceReference(face_shape, flip=flip)
        search = FINE_SEARCH if ref.vectorised else FREECAD_PATH_SEARCH
    worst = {}
    for kind in model.KINDS:
        patches = model.patches(kind, index)
        if len(patches) == 0:
            continue
        if info.surface is None:
            ref.reset() if ref.vectorised else None
        errs = measure(patches, ref, **search)
        for key, attr in tol_keys:
            vals = getattr(errs, attr)
            if len(vals) and not np.all(np.isnan(vals)):
                worst[key] = max(worst.get(key, 0.0), float(np.nanmax(vals)))
    return worst


LIMITS = (("max_radial_percent", "max_abs_radial_percent", "radial_percent"),
          ("max_normal_deg", "max_normal_deg", "normal_deg"),
          ("max_distance", "max_abs_distance", "distance"))


def check_honest(model, shape, tolerance, flipped=(), infos=None):
    """Every face's status agrees with its maxima re-measured here against the tolerance
    ({radial_percent, normal_deg, distance}, None = not asked): ok faces are within it,
    failed faces with patches miss it.  Returns {face: re-measured maxima}."""
    from NagataWB.cadinput import recognize
    limits = [(k, a, tolerance[t]) for k, a, t in LIMITS if tolerance.get(t) is not None]
    out = {}
    for face in model.faces:
        index = face["index"]
        face_shape = shape.Faces[index - 1]
        info = infos[index] if infos is not None else recognize.recognize(face_shape)
        if not any(len(model.patches(k, index)) for k in model.KINDS):
            continue
        worst = remeasure(model, face_shape, index, info, index in flipped,
                          [(k, a) for k, a, _ in limits])
        within = all(worst.get(k, 0.0) <= lim * (1.0 + SLACK) for k, _, lim in limits)
        assert within == (face["status"] == "ok"), (index, face["type"], face["status"],
                                                    worst, face["measured"])
        out[index] = worst
    return out
