# SPDX-License-Identifier: LGPL-2.1-or-later
"""Property test over NagataWB.models.random_solid: seeded random tool solids converted
through the API, each result checked from its native JSON, not from the pipeline's own
figures: no NaN, watertight (every interior mesh edge has one curve), outward normals,
and a report that does not lie (faces reported ok really are within the tolerance)."""
import math

import numpy as np
import pytest

import modelcheck

LOOSE = {"radial_percent": 0.05, "normal_deg": 0.3}
DEFAULT = {"radial_percent": 0.02, "normal_deg": 0.1}
# seeds: 10 at the loose tolerance, 3 at the defaults, picked so that every builder of
# random_solid appears (punch 0; cylinder 1, 6, 9; cross 4; die 7, 100; box with holes,
# chamfers or fillets with corner spheres 14, 27, 35, 37, 34; cylinder 101)
CASES = [(seed, LOOSE) for seed in (0, 1, 4, 6, 7, 9, 14, 27, 35, 37)] + \
    [(seed, DEFAULT) for seed in (100, 101, 34)]


@pytest.mark.parametrize("seed, tol", CASES, ids=["seed%d-%s" % (s, "loose" if t is LOOSE else "default")
                                                   for s, t in CASES])
def test_random_solid(seed, tol):
    from NagataWB import models
    from NagataWB.cadinput import recognize
    from NagataWB.pipeline import Options, convert

    shape, recipe = models.random_solid(seed, describe=True)
    size = shape.BoundBox.DiagonalLength
    result = convert(shape, Options(**tol))
    assert result.exit_code in (0, 1), recipe
    model = modelcheck.native_model(result)
    totals = result.report["totals"]

    # watertight: the report's figure, then recomputed from the JSON
    assert totals["max_gap"] < 1e-9 * size, (recipe, totals["max_gap"])
    uses = modelcheck.edge_curves(model)
    counts = np.array([len(v) for v in uses.values()])
    assert (counts == 2).all(), (recipe, "edges used %s times" % sorted(set(counts.tolist())))
    worst = max(float(np.abs(c[0] - c[1]).max()) for c in uses.values())
    assert worst / 4.0 < 1e-9 * size, (recipe, worst)

    # outward normals: a step along the normal at patch centres leaves the solid, a step
    # against it enters it
    modelcheck.check_outward(model, shape, np.random.default_rng(seed))

    # the report does not lie: recompute every face's maxima against the recognised
    # surface with a finer search than the pipeline's
    infos = {i: recognize.recognize(f) for i, f in enumerate(shape.Faces, start=1)}
    assert all(info.surface is not None for info in infos.values()), recipe
    modelcheck.check_honest(model, shape, dict(tol), infos=infos)
    faces = {f["index"]: f for f in model.faces}
    failed = sorted(i for i, f in faces.items() if f["status"] != "ok")
    assert failed == sorted(totals["failed_faces"]) and (result.exit_code == 1) == bool(failed)
    assert math.isfinite(totals["max_normal_deg"])
