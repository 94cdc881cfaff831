# SPDX-License-Identifier: LGPL-2.1-or-later
"""Property test over NagataWB.models.random_solid: seeded random tool solids converted
through the API, each result checked from its native JSON, not from the pipeline's own
figures: no NaN, watertight (every interior mesh edge has one curve), outward normals,
and a report that does not lie (faces reported ok really are within the tolerance)."""
import json
import math

import numpy as np
import pytest

from core.errors import measure
from core.model import loads
from core.nagata import QUAD_EDGES, TRI_EDGES

LOOSE = {"radial_percent": 0.05, "normal_deg": 0.3}
DEFAULT = {"radial_percent": 0.02, "normal_deg": 0.1}
# seeds: 10 at the loose tolerance, 3 at the defaults, picked so that every builder of
# random_solid appears (punch 0; cylinder 1, 6, 9; cross 4; die 7, 100; box with holes,
# chamfers or fillets with corner spheres 14, 27, 35, 37, 34; cylinder 101)
CASES = [(seed, LOOSE) for seed in (0, 1, 4, 6, 7, 9, 14, 27, 35, 37)] + \
    [(seed, DEFAULT) for seed in (100, 101, 34)]
SLACK = 1e-6
OUTSIDE_SAMPLES = 150


def _reject_nan(token):
    raise ValueError("non-finite number %s in the native JSON" % token)


def _edge_curves(model):
    """{(a, b) sorted node pair: [c vectors of the patches using it]} over all patches."""
    uses = {}
    for kind, pairs in (("tri", TRI_EDGES), ("quad", QUAD_EDGES)):
        b = model.blocks[kind]
        for p in range(len(b["conn"])):
            for e, (i, j) in enumerate(pairs):
                a, z = int(b["conn"][p, i]), int(b["conn"][p, j])
                if a == z:      # the collapsed side of an apex quad
                    continue
                uses.setdefault((min(a, z), max(a, z)), []).append(b["c"][p, e])
    return uses


def _centres(model, rng):
    """(points, unit normals) at the centres of up to OUTSIDE_SAMPLES random patches."""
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
    pick = rng.choice(len(pts), size=min(OUTSIDE_SAMPLES, len(pts)), replace=False)
    return pts[pick], nrm[pick]


@pytest.mark.parametrize("seed, tol", CASES, ids=["seed%d-%s" % (s, "loose" if t is LOOSE else "default")
                                                   for s, t in CASES])
def test_random_solid(seed, tol):
    import FreeCAD
    from NagataWB import models
    from NagataWB.cadinput import recognize
    from NagataWB.pipeline import Options, convert
    from core import model as native

    shape, recipe = models.random_solid(seed, describe=True)
    size = shape.BoundBox.DiagonalLength
    result = convert(shape, Options(**tol))
    assert result.exit_code in (0, 1), recipe
    text = native.dumps(result.model)
    json.loads(text, parse_constant=_reject_nan)
    model = loads(text)
    totals = result.report["totals"]
    assert np.isfinite(model.nodes).all()

    # watertight: the report's figure, then recomputed from the JSON
    assert totals["max_gap"] < 1e-9 * size, (recipe, totals["max_gap"])
    uses = _edge_curves(model)
    counts = np.array([len(v) for v in uses.values()])
    assert (counts == 2).all(), (recipe, "edges used %s times" % sorted(set(counts.tolist())))
    worst = max(float(np.abs(c[0] - c[1]).max()) for c in uses.values())
    assert worst / 4.0 < 1e-9 * size, (recipe, worst)

    # outward normals: a step along the normal at patch centres leaves the solid, a step
    # against it enters it
    rng = np.random.default_rng(seed)
    x, n = _centres(model, rng)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    eps = 1e-3 * size
    inside = lambda p: shape.isInside(FreeCAD.Vector(*p), 1e-9 * size, True)  # noqa: E731
    out_bad = [i for i in range(len(x)) if inside(x[i] + eps * n[i])]
    in_bad = [i for i in range(len(x)) if not inside(x[i] - eps * n[i])]
    assert out_bad == [] and in_bad == [], (recipe, len(out_bad), len(in_bad), len(x))

    # the report does not lie: recompute every face's maxima against the recognised
    # surface with a finer search than the pipeline's
    faces = {f["index"]: f for f in model.faces}
    limits = (("max_radial_percent", "max_abs_radial_percent", tol["radial_percent"]),
              ("max_normal_deg", "max_normal_deg", tol["normal_deg"]))
    for index, face in faces.items():
        info = recognize.recognize(shape.Faces[index - 1])
        assert info.surface is not None, (recipe, index, info.kind)
        worst = {}
        for kind in model.KINDS:
            patches = model.patches(kind, index)
            if len(patches) == 0:
                continue
            errs = measure(patches, info.surface, grid=12, starts=6)
            for key, attr, _ in limits:
                vals = getattr(errs, attr)
                if len(vals) and not np.all(np.isnan(vals)):
                    worst[key] = max(worst.get(key, 0.0), float(np.nanmax(vals)))
        within = all(worst.get(key, 0.0) <= limit * (1.0 + SLACK) for key, _, limit in limits)
        if face["status"] == "ok":
            assert within, (recipe, index, face["type"], worst, face["measured"])
        else:
            assert not within, (recipe, index, face["type"], worst, face["measured"])
    failed = sorted(i for i, f in faces.items() if f["status"] != "ok")
    assert failed == sorted(totals["failed_faces"]) and (result.exit_code == 1) == bool(failed)
    assert math.isfinite(totals["max_normal_deg"])
