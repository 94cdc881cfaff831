# SPDX-License-Identifier: LGPL-2.1-or-later
"""Verification of a contact model against the exact CAD faces (pipeline stage 7).

Canonical faces are measured against their analytic surface (seed eqs. 9 and 10, fully
vectorised in core.errors); free-form faces against the CAD face itself: distance along
the face normal from the projected foot point, that distance in percent of the local
smallest radius of curvature, and the normal angle.  Gaps are measured along every mesh
edge shared by two patches, orientation as the agreement of each patch's own normal with
its corner normals.
"""
import numpy as np
from scipy.spatial import cKDTree

from core.errors import measure
from core.nagata import QUAD_EDGES, TRI_EDGES
from core.surfaces import angle_deg, normal_angle_deg
from NagataWB.verification import bspline

# free-form faces on FreeCAD's path (not B-spline/Bezier) are measured one point at a
# time: a coarser search, one start per patch.  Vectorised faces (FaceReference.vectorised)
# take core.errors.measure's defaults like canonical faces: on the U-channel at default
# tolerances verification takes 42 s with them, 8.4 s with this search (248 s before, all
# through FreeCAD), and they find normal maxima up to 0.1 % higher
FREEFORM_GRID, FREEFORM_ITERATIONS, FREEFORM_STARTS = 6, 5, 1
# vectorised free-form faces: the default grid, 6 pattern-search steps and 2 starts per
# patch and measure.  On the same patches as the default search (16 steps, 4 starts) the
# face maxima agree to 2e-5 and no patch's maximum is more than 3 % lower, at 0.4 times
# the cost (bench/freeform_cost.py: 10 082 patches of a B-spline sheet, U-channel faces)
VECTOR_SEARCH = {"grid": 8, "iterations": 6, "starts": 2}
# every face: a patch's maxima are searched only from grid samples at least this share
# of the face's largest (core.errors.measure); the face maxima, which decide its status,
# are those of the full search.  Verification of the housing top's 65 310 free-form
# patches took 113 s with the full search; a 3 628-patch blend 9.7 s, 2.4 s with this.
SEARCH_SHARE = 0.5
# every face but those measured finely: each patch is first sampled on a grid of this
# many intervals, and only the patches whose coarse maxima reach core.errors.SCREEN_SHARE
# of the face's are sampled on the full grid and searched (core.errors.measure's screen)
SCREEN_GRID = 4


class FaceReference:
    """deviation(x, n) against a FreeCAD face, for faces with no analytic form.

    Projection by Gauss-Newton on the face's surface from the nearest point of a sample
    grid over the face's parameter box, clamped to that box.  B-spline and Bezier
    surfaces (most free-form CAD faces), extrusions of B-spline or Bezier curves and
    revolutions of B-spline, Bezier, line, circle or ellipse profiles are evaluated with
    numpy (NagataWB.verification.bspline): the whole array of points is projected at
    once, and the radius of curvature is the one at each point's own foot.  Other
    surfaces (offsets, revolutions of other curves, ...) go through FreeCAD one point at
    a time: OCC's own Surface.parameter() costs about 2 ms
    per point on a B-spline, that loop about 180 us, the numpy path about 7 us (CPU time
    per point 0.01 mm off a U-channel bend, measured on a loaded 2-core machine).

    On the numpy path the error sampler's calls are warm-started: it asks again and
    again for points a fraction of a patch from those of its last call, so each point
    starts from the nearest foot of that call (see _starts), and most points need one
    evaluation of the surface instead of four (bench/freeform_cost.py)."""

    GRID = 40
    ITERATIONS = 8
    # the numpy path: converged points leave the iteration, so the few slow ones (near a
    # pole, where the parametrisation degenerates) may take more steps at no real cost
    VECTOR_ITERATIONS = 30
    # a foot is accepted when the next Gauss-Newton step is shorter than this share of the
    # face's size: the normal there is then off by curvature x step (1e-10 rad on a 0.1 mm
    # fillet 100 mm long), the distance by its square.  (1e-10 takes 1.5 evaluations per
    # point, this 1.8, 1e-13 2.0: on the sheet of bench/freeform_cost.py)
    STEP_RTOL = 1e-12

    def __init__(self, face, flip=False, vectorise=True, remember=True):
        """vectorise=False forces the FreeCAD path, remember=False starts every point
        from the start grid (both for comparisons)."""
        import FreeCAD
        self.face = face
        self.surface = face.Surface
        self.sign = -1.0 if flip else 1.0
        self.remember = remember
        # face.normalAt respects the face orientation, Surface.normal does not
        self.orientation = -1.0 if face.Orientation == "Reversed" else 1.0
        u0, u1, v0, v1 = face.ParameterRange
        self.box = (u0, u1, v0, v1)
        self.Vector = FreeCAD.Vector
        self.nurbs = None
        if vectorise and bspline.supports(self.surface):
            try:
                self.nurbs = bspline.from_freecad(self.surface, box=self.box)
            except bspline.BSplineError:
                self.nurbs = None       # not read faithfully: FreeCAD answers instead
        self.grid_shape = self._grid_shape()
        us = np.linspace(u0, u1, self.grid_shape[0])
        vs = np.linspace(v0, v1, self.grid_shape[1])
        self.grid_uv = np.array([(u, v) for u in us for v in vs])
        if self.nurbs is not None:
            grid_eval = self.nurbs.evaluate(self.grid_uv[:, 0], self.grid_uv[:, 1], 2)
            x, xu, xv = grid_eval[:3]
            self.grid_xyz = x
            self._size = max(float(np.ptp(x, axis=0).max()), 1e-300)
            # spacing of the start grid: a remembered foot farther than this is no better start
            self._near = float(np.median(np.linalg.norm(np.diff(x.reshape(*self.grid_shape, 3), axis=1), axis=2)))
            area = np.linalg.norm(np.cross(xu, xv), axis=1)
            # typical |S_u x S_v| of the face, the scale of the degenerate-normal test
            self._area_scale = float(np.median(area))
            if not self._area_scale > 0:
                self._area_scale = float(np.max(area, initial=0.0))
            # no start on a pole or apex row: Gauss-Newton has no metric there
            regular = _regular_starts(area, self._area_scale)
            self._start_uv = self.grid_uv[regular]
            # the first Gauss-Newton step of every point needs no evaluation of its own
            self._start_eval = (x[regular], xu[regular], xv[regular])
            self._tree = cKDTree(x[regular])
            self._grid_feet = self._feet_of(self._start_uv[:, 0], self._start_uv[:, 1],
                                            [a[regular] for a in grid_eval])
            self._memory = None
        else:
            self.grid_xyz = np.array([tuple(self.surface.value(u, v)) for u, v in self.grid_uv])
            # no start on a pole or apex row here either: Gauss-Newton stops at once there,
            # and a point beside a revolved nose took the tip for its foot (0.285 mm and
            # 62 deg "errors" of patches within 0.002 mm of the face)
            area = np.empty(len(self.grid_uv))
            for k, (u, v) in enumerate(self.grid_uv):
                try:
                    area[k] = self.surface.getDN(u, v, 1, 0).cross(self.surface.getDN(u, v, 0, 1)).Length
                except Exception:      # (OCC refusing a derivative there)
                    area[k] = 0.0
            scale = float(np.median(area))
            regular = _regular_starts(area, scale if scale > 0 else float(area.max(initial=0.0)))
            self.grid_uv, self.grid_xyz = self.grid_uv[regular], self.grid_xyz[regular]
            self._free = self._free_box()

    def _values(self, uv):
        """Surface points at parameters uv (K, 2)."""
        if self.nurbs is not None:
            return self.nurbs.evaluate(uv[:, 0], uv[:, 1], 0)[0]
        return np.array([tuple(self.surface.value(u, v)) for u, v in uv])

    def _grid_shape(self):
        """Points of the start grid along u and v: GRID x GRID in all, spread so that
        their spacing on the surface is about the same both ways.  A square grid over a
        thread's flank (b123d_M6-1x12-countersunk-screw.step: 57 by 1 in parameters, some
        120 mm by 1 mm) puts a point's nearest start on the next turn, and Gauss-Newton
        then finds that turn's foot, 1.7 mm off a patch that lay on the face."""
        n = self.GRID
        u0, u1, v0, v1 = self.box
        # lengths of three iso-lines each way, finely sampled (a coarse grid's chords
        # would cut across the turns of a thread)
        k = 257
        t = np.linspace(0.0, 1.0, k)
        lengths = []
        for line in (lambda a, b: (u0 + (u1 - u0) * b, v0 + (v1 - v0) * a),
                     lambda a, b: (u0 + (u1 - u0) * a, v0 + (v1 - v0) * b)):
            uv = np.array([line(a, b) for a in (0.25, 0.5, 0.75) for b in t])
            try:
                x = self._values(uv).reshape(3, k, 3)
            except Exception:       # OCC cannot evaluate everywhere in the box: square
                return n, n
            lengths.append(float(np.median(np.linalg.norm(np.diff(x, axis=1), axis=2).sum(axis=1))))
        along_u, along_v = lengths
        if not (along_u > 0 and along_v > 0):
            return n, n
        nu = int(round(n * np.sqrt(along_u / along_v)))
        nu = min(max(nu, 4), n * n // 4)
        return nu, max(4, int(round(n * n / nu)))

    @property
    def vectorised(self):
        """True when points are measured with numpy, False when through FreeCAD."""
        return self.nurbs is not None

    def _start(self, pts):
        """Grid (u, v) nearest to each point, in blocks to bound memory."""
        if self.nurbs is not None:
            return self._start_uv[self._tree.query(pts)[1]]
        out = np.empty((len(pts), 2))
        for s in range(0, len(pts), 2048):
            d = np.linalg.norm(pts[s:s + 2048, None, :] - self.grid_xyz[None, :, :], axis=2)
            out[s:s + 2048] = self.grid_uv[np.argmin(d, axis=1)]
        return out

    def project(self, p, u, v):
        """Foot point parameters of p near (u, v), kept inside the parameter box."""
        S = self.surface
        u0, u1, v0, v1 = self._free
        for _ in range(self.ITERATIONS):
            x = S.value(u, v)
            su = S.getDN(u, v, 1, 0)
            sv = S.getDN(u, v, 0, 1)
            r = self.Vector(*p) - x
            a11, a12, a22 = su.dot(su), su.dot(sv), sv.dot(sv)
            b1, b2 = su.dot(r), sv.dot(r)
            # (a trace of damping, as on the numpy path: on a pole row S_u = 0, the step in
            # v still exists)
            damping = 1e-12 * (a11 + a22)
            a11, a22 = a11 + damping, a22 + damping
            det = a11 * a22 - a12 * a12
            if not det > 0:
                break
            du = (a22 * b1 - a12 * b2) / det
            dv = (a11 * b2 - a12 * b1) / det
            u = min(max(u + du, u0), u1)
            v = min(max(v + dv, v0), v1)
            if abs(du) <= 1e-12 * (1.0 + abs(u)) and abs(dv) <= 1e-12 * (1.0 + abs(v)):
                break
        return u, v

    def _free_box(self):
        """The parameter box without its bounds in a periodic direction the face spans
        over a whole period (its seam is no boundary: a point just before the seam whose
        nearest start lies just after it must cross; clamped there, a revolved nose's
        seam patches measured 3.1 deg and 0.012 mm off a face they lie on)."""
        u0, u1, v0, v1 = self.box
        S = self.surface
        for axis, periodic, period in ((0, S.isUPeriodic, S.UPeriod), (1, S.isVPeriodic, S.VPeriod)):
            try:
                spans = periodic() and (u1 - u0 if axis == 0 else v1 - v0) >= period() * (1.0 - 1e-12)
            except Exception:      # (a surface that cannot say)
                spans = False
            if spans and axis == 0:
                u0, u1 = -np.inf, np.inf
            elif spans:
                v0, v1 = -np.inf, np.inf
        return u0, u1, v0, v1

    def project_many(self, pts, u, v, first):
        """Gauss-Newton feet of points (P, 3) from (u, v) (numpy path), with the surface
        evaluated to second order at every step: a point leaves the iteration when the
        step from where it stands, as taken (after the clamp), is shorter on the surface
        than STEP_RTOL of the face's size, and that evaluation is its foot's (no extra
        pass for the curvature).  first: (S, S_u, S_v) at the start (u, v): the first
        step costs no evaluation, and a point whose first step is already that short
        keeps its start (done0).  Clamped to the parameter box, except in a periodic
        direction the face spans over a whole period: its seam is no boundary there.
        Returns u, v, done0 and the evaluation (S, S_u, S_v, S_uu, S_uv, S_vv) at the
        feet (rows of done0 points left unset)."""
        u0, u1, v0, v1 = self.box
        # a step longer than half the box comes from a nearly singular metric (next to a
        # pole): shortened, so the point cannot leave for a far part of the surface
        umax, vmax = 0.5 * (u1 - u0), 0.5 * (v1 - v0)
        for i, (a, z) in enumerate(((u0, u1), (v0, v1))):
            period = self.nurbs.periods[i]
            if period is not None and z - a >= period * (1.0 - 1e-12):
                if i == 0:
                    u0, u1 = -np.inf, np.inf
                else:
                    v0, v1 = -np.inf, np.inf
        tol = self.STEP_RTOL * self._size
        u, v = np.array(u, dtype=float), np.array(v, dtype=float)
        out = [np.empty((len(pts), 3)) for _ in range(6)]
        done0 = np.zeros(len(pts), dtype=bool)
        active = np.arange(len(pts))
        for step in range(self.VECTOR_ITERATIONS + 1):
            if not len(active):
                break
            if step == 0:
                x, su, sv = first
                ev = None
            else:
                ev = self.nurbs.evaluate(u[active], v[active], 2)
                x, su, sv = ev[:3]
            if step == self.VECTOR_ITERATIONS:
                done = np.ones(len(active), dtype=bool)
            else:
                r = pts[active] - x
                a11 = np.einsum("ij,ij->i", su, su)
                a12 = np.einsum("ij,ij->i", su, sv)
                a22 = np.einsum("ij,ij->i", sv, sv)
                b1 = np.einsum("ij,ij->i", su, r)
                b2 = np.einsum("ij,ij->i", sv, r)
                # a trace of damping: on a pole row (S_u = 0) the step in v still exists, so
                # a point that reached the pole moves off it again
                damping = 1e-12 * (a11 + a22)
                a11, a22 = a11 + damping, a22 + damping
                det = a11 * a22 - a12 * a12
                ok = det > 0
                safe = np.where(ok, det, 1.0)
                du = (a22 * b1 - a12 * b2) / safe
                dv = (a11 * b2 - a12 * b1) / safe
                with np.errstate(invalid="ignore", divide="ignore"):
                    shorten = np.fmin(1.0, np.fmin(umax / np.abs(du), vmax / np.abs(dv)))
                nu = np.clip(u[active] + du * shorten, u0, u1)
                nv = np.clip(v[active] + dv * shorten, v0, v1)
                # the step as taken: a coordinate held by the box is not moving any more
                mu, mv = nu - u[active], nv - v[active]
                moved = np.linalg.norm(su * mu[:, None] + sv * mv[:, None], axis=1)
                done = ~ok | ~(moved > tol)
                go = ~done
                u[active[go]] = nu[go]
                v[active[go]] = nv[go]
            if step == 0:
                done0[active[done]] = True
            else:
                for o, e in zip(out, ev):
                    o[active[done]] = e[done]
            active = active[~done]
        return u, v, done0, out

    def feet_from(self, pts, u, v):
        """Numpy path: (u, v, foot points) of points (P, 3) by Gauss-Newton from their
        given (u, v), each (P,) (a node's own parameters, near its foot); None on the
        FreeCAD path."""
        if self.nurbs is None:
            return None
        pts = np.asarray(pts, float).reshape(-1, 3)
        u, v = np.array(u, float), np.array(v, float)
        first = self.nurbs.evaluate(u, v, 1)
        u, v, done0, ev = self.project_many(pts, u, v, first)
        foot = np.where(done0[:, None], first[0], ev[0])
        return u, v, foot

    def _min_radius(self, u, v):
        try:
            kmax = max(abs(self.surface.curvature(u, v, "Max")), abs(self.surface.curvature(u, v, "Min")))
        except Exception:  # OCC fails at singular points: no radius there
            kmax = 0.0
        return 1.0 / kmax if kmax > 0 else np.inf

    def reset(self):
        """Forget the feet of the last call (see foot)."""
        self._memory = None

    def _feet_of(self, u, v, ev):
        """Foot records {u, v, x, xu, xv, normal, rmin} from an order-2 evaluation at (u, v):
        normal unit (face orientation applied, not the flip), rmin the smallest radius of
        curvature (inf where the curvature is zero or, as at a pole, not defined)."""
        x, xu, xv, xuu, xuv, xvv = ev
        normal, degenerate = bspline.unit_normals(xu, xv, self._area_scale)
        kmax, kmin = bspline.principal_curvatures(xu, xv, xuu, xuv, xvv, normal)
        k = np.fmax(np.abs(kmax), np.abs(kmin))
        with np.errstate(divide="ignore"):
            rmin = np.where(k > 0, 1.0 / np.where(k > 0, k, 1.0), np.inf)
        rmin[degenerate] = np.inf
        for i in np.flatnonzero(degenerate):
            normal[i] = self._limit_normal(float(u[i]), float(v[i]))
        return {"u": u, "v": v, "x": x, "xu": xu, "xv": xv, "normal": normal * self.orientation, "rmin": rmin}

    def _limit_normal(self, u, v):
        """The normal at a degenerate foot (a pole, an apex, a collapsed side): OCC's,
        found from higher derivatives, unless it opposes S_u x S_v a little way towards
        the middle of the face's parameter range (the limit from inside the face), which
        is then taken. At the collapsed cusp corners of gmsh's U_Joint_2.stp OCC's was
        the opposite one, and patches that did not fold were measured at 180 deg."""
        try:
            occ = np.array(tuple(self.surface.normal(u, v)))
        except Exception:       # OCC has none: the limit alone (or the point is not measured)
            occ = np.full(3, np.nan)
        u0, u1, v0, v1 = self.face.ParameterRange
        mu, mv = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
        for step in (1e-6, 1e-4, 1e-2):
            _, su, sv = self.nurbs.evaluate(np.array([u + step * (mu - u)]),
                                            np.array([v + step * (mv - v)]), order=1)
            n, degenerate = bspline.unit_normals(su, sv, self._area_scale)
            if not degenerate[0]:
                return occ if np.dot(occ, n[0]) > 0 else n[0]
        return occ

    def _starts(self, pts, rows):
        """For each point the index of its start: into the grid feet (from_memory False)
        or into the last call's feet (True).  The error sampler calls with rows of the same
        patches again and again, each row's points within a fraction of the patch of the
        last call's: their nearest foot in that row is the start (a few hundredths of an
        element away, where the grid's nearest is up to an element away).  A first call,
        or rows that changed, take the nearer of the grid's and the last call's points."""
        P = len(pts)
        mem = self._memory
        if mem is None:
            return self._tree.query(pts)[1], np.zeros(P, dtype=bool)
        if rows is not None and mem["rows"] == rows and P % rows == 0:
            new = pts.reshape(rows, -1, 3)
            old = mem["pts"].reshape(rows, -1, 3)
            # squared distances within each row (a batched product: einsum does not use BLAS)
            d2 = np.einsum("mkd,mkd->mk", new, new)[:, :, None] - 2.0 * np.matmul(new, old.transpose(0, 2, 1)) \
                + np.einsum("mjd,mjd->mj", old, old)[:, None, :]
            j = np.argmin(d2, axis=2)
            index = (np.arange(rows)[:, None] * old.shape[1] + j).ravel()
            d = np.linalg.norm(pts - mem["pts"][index], axis=1)
        else:
            if "tree" not in mem:
                mem["tree"] = cKDTree(mem["pts"])
            d, index = mem["tree"].query(pts)
        # the grid is asked only where the remembered foot is not clearly near
        use = d <= 0.25 * self._near
        far = np.flatnonzero(~use)
        grid_i = np.zeros(P, dtype=np.intp)
        if len(far):
            grid_d, grid_i[far] = self._tree.query(pts[far])
            use[far] = d[far] <= grid_d
        return np.where(use, index, grid_i), use

    def foot(self, pts, rows=None):
        """Numpy path: foot parameters (P,), (P,), foot points, unit surface normals
        (face orientation applied, not the flip) and smallest radii of curvature (inf
        where the curvature is zero or, as at a pole, not defined) of points (P, 3).
        rows: the points are that many rows of a sampler's array: their feet are kept as
        starts for the next call (see _starts; reset() forgets them)."""
        pts = np.asarray(pts, dtype=float).reshape(-1, 3)
        index, use = self._starts(pts, rows)
        grid, mem = self._grid_feet, self._memory

        def start(key):
            a = grid[key][np.where(use, 0, index)]
            if use.any():
                a[use] = mem[key][index[use]]
            return a
        start_rec = {k: start(k) for k in ("u", "v", "x", "xu", "xv", "normal", "rmin")}
        u, v, done0, ev = self.project_many(pts, start_rec["u"], start_rec["v"],
                                            (start_rec["x"], start_rec["xu"], start_rec["xv"]))
        moved = ~done0
        feet = self._feet_of(u[moved], v[moved], [e[moved] for e in ev])
        out = {}
        for k, a in start_rec.items():
            a = a.copy()
            a[moved] = feet[k]
            out[k] = a
        if rows is not None and self.remember:
            out["pts"] = pts
            out["rows"] = rows
            self._memory = out
        return out["u"], out["v"], out["x"], out["normal"], out["rmin"]

    def deviation(self, x, n):
        """x (P, K, 3) as core.errors.measure passes it, one row per patch.  Numpy path:
        the smallest radius of curvature at each point's foot.  FreeCAD path: taken once
        per row (at its first point's foot), as the radial error's r of that patch; it
        varies little across one patch."""
        if self.nurbs is not None:
            return self._deviation_numpy(x, n)
        shape = x.shape[:-1]
        rows = x.reshape(-1, x.shape[-2] if x.ndim > 2 else 1, 3)
        pts = rows.reshape(-1, 3)
        starts = self._start(pts)
        S = self.surface
        d = np.empty(len(pts))
        rmin = np.empty(len(pts))
        nf = np.empty((len(pts), 3))
        per_row = rows.shape[1]
        for k, p in enumerate(pts):
            u, v = self.project(p, *starts[k])
            foot = S.value(u, v)
            nn = S.normal(u, v) * self.orientation
            nf[k] = (nn.x, nn.y, nn.z)
            d[k] = (self.Vector(*p) - foot).dot(nn)
            rmin[k] = self._min_radius(u, v) if k % per_row == 0 else rmin[k - 1]
        nf *= self.sign
        d *= self.sign
        radial = np.where(np.isfinite(rmin), d / np.where(np.isfinite(rmin), rmin, 1.0) * 100.0, np.nan)
        normal = normal_angle_deg(n.reshape(-1, 3), nf)
        return d.reshape(shape), radial.reshape(shape), normal.reshape(shape)

    def _deviation_numpy(self, x, n):
        shape = x.shape[:-1]
        pts = x.reshape(-1, 3)
        _, _, foot, nf, rmin = self.foot(pts, rows=shape[0] if len(shape) > 1 else None)
        nf = nf * self.sign
        d = np.einsum("ij,ij->i", pts - foot, nf)
        finite = np.isfinite(rmin)
        radial = np.where(finite, d / np.where(finite, rmin, 1.0) * 100.0, np.nan)
        normal = normal_angle_deg(n.reshape(-1, 3), nf)
        return d.reshape(shape), radial.reshape(shape), normal.reshape(shape)


# patches measured again after their curves changed (few): a finer search, as the
# independent checks use (a straightened fusee cylinder passed the default search at
# 0.1 deg and had 3.2 deg found by the finer one)
# (searched from the grid samples at least SEARCH_SHARE of the face's largest, as every
# face is: a curvature-metric face of gmsh_Top.brep, 2 238 patches, was measured in
# 32.8 s a pass with every patch searched)
FINE_SEARCH = {"grid": 12, "starts": 6, "search_share": SEARCH_SHARE}


def _regular_starts(area, scale):
    """Start points whose |S_u x S_v| is not degenerate against the face's typical `scale`
    (all of them if none is)."""
    regular = area > bspline.DEGENERATE_RTOL * scale
    return regular if regular.any() else np.ones(len(area), dtype=bool)


def _measure(patches, reference, freeform, fine=False, tolerance=None, every=False):
    """Per-patch errors of one face's patches of one kind, with the face's search (fine:
    the finer one, where the reference is vectorised, every patch searched from its own
    best samples if every; tolerance: {radial_percent, distance, normal_deg}, the levels
    of the coarse screen)."""
    levels = None if tolerance is None else \
        (tolerance.get("radial_percent"), tolerance.get("distance"), tolerance.get("normal_deg"))
    if fine and (not freeform or getattr(reference, "vectorised", False)):
        if freeform:
            reference.reset()
        return measure(patches, reference, **(dict(FINE_SEARCH, search_share=None) if every else FINE_SEARCH))
    if freeform and not getattr(reference, "vectorised", False):
        return measure(patches, reference, grid=FREEFORM_GRID, iterations=FREEFORM_ITERATIONS,
                       starts=FREEFORM_STARTS, search_share=SEARCH_SHARE)
    if freeform:
        reference.reset()       # feet remembered from another kind's patches: no start
        return measure(patches, reference, search_share=SEARCH_SHARE, screen=SCREEN_GRID,
                       screen_levels=levels, **VECTOR_SEARCH)
    return measure(patches, reference, search_share=SEARCH_SHARE, screen=SCREEN_GRID, screen_levels=levels)


def face_maxima(per_kind):
    """The face maxima of per-kind PatchErrors (NaN measures do not count)."""
    maxima = {}
    for key, attr in (("max_radial_percent", "max_abs_radial_percent"),
                      ("max_normal_deg", "max_normal_deg"), ("max_distance", "max_abs_distance")):
        vals = [np.nanmax(getattr(e, attr)) for e in per_kind.values()
                if len(getattr(e, attr)) and not np.all(np.isnan(getattr(e, attr)))]
        maxima[key] = float(max(vals)) if vals else None
    return maxima


def measure_face(model, face_index, reference, freeform=False, fine=False, tolerance=None):
    """Per-patch errors of one CAD face's patches: {kind: PatchErrors} and the face maxima.
    Collapsed quads [P, B, C, P] (at a cusp corner or an apex) are measured again with the
    finer search: their largest error sits at the collapsed corner, where the default one
    missed it (0.05 against 3.2 deg on a cylinder of gmsh_917_fusee.stp).  fine: every
    patch with the finer search (long triangles of a free-form face laid out by its
    curvature: the default one found 0.0987 deg on a face of uchannel1_default.step where
    the finer one finds 0.130).  tolerance: the admissible errors ({radial_percent,
    distance, normal_deg}): the coarse screen's levels (SCREEN_GRID); without it, the
    screen is relative to the face's worst patch alone."""
    per_kind = {}
    for kind in model.KINDS:
        patches = model.patches(kind, face_index)
        if len(patches) == 0:
            continue
        per_kind[kind] = _measure(patches, reference, freeform, fine=fine, tolerance=tolerance)
    if "quad" in per_kind:
        b = model.blocks["quad"]
        conn = b["conn"][b["face"] == face_index]
        collapsed = conn[:, 0] == conn[:, 3]
        if collapsed.any():
            # (each searched on its own: the largest error sits in a sliver of the patch
            # beside its collapsed corner, where the samples are undefined, and searched
            # only from the samples near the collapsed quads' largest, a fusee cylinder's
            # 1.12 deg was found as 0.004)
            return per_kind, remeasure_patches(model, face_index, reference, per_kind,
                                               {"quad": collapsed}, freeform=freeform, every=True)
    return per_kind, face_maxima(per_kind)


def remeasure_patches(model, face_index, reference, per_kind, changed, freeform=False, every=False):
    """Measure again only the patches of one face whose curves changed since per_kind was
    measured (changed: {kind: bool mask over model.patches(kind, face_index)}), writing
    their maxima into per_kind; returns the face maxima.  every: each of them searched
    from its own best samples (no SEARCH_SHARE)."""
    for kind, mask in changed.items():
        if kind not in per_kind or not mask.any():
            continue
        rows = np.flatnonzero(mask)
        errors = _measure(model.patches(kind, face_index).subset(rows), reference, freeform,
                          fine=True, every=every)
        for attr in ("max_abs_radial_percent", "max_normal_deg", "max_abs_distance"):
            values = np.array(getattr(per_kind[kind], attr), dtype=float)
            values[rows] = getattr(errors, attr)
            setattr(per_kind[kind], attr, values)
    return face_maxima(per_kind)


def patch_ratios(per_kind, tolerance):
    """Worst measured/admissible ratio of every patch, {kind: (P,)} in the order of
    model.patches(kind, face) (> 1: the patch misses); tolerance: {radial_percent,
    normal_deg, distance}, None for a tolerance not asked.  NaN measures do not count."""
    out = {}
    for kind, e in per_kind.items():
        worst = np.zeros(len(e.max_normal_deg))
        for attr, key in (("max_abs_radial_percent", "radial_percent"), ("max_normal_deg", "normal_deg"),
                          ("max_abs_distance", "distance")):
            tol = tolerance.get(key)
            if tol is not None:
                worst = np.fmax(worst, getattr(e, attr) / tol)
        out[kind] = worst
    return out


def patch_centres(model, face_index):
    """{kind: (P, 3)} centre points of one face's patches (same order as patch_ratios)."""
    out = {}
    for kind in model.KINDS:
        patches = model.patches(kind, face_index)
        if len(patches) == 0:
            continue
        # local coordinates of the centroid: triangles have v <= u, corners (0,0) (1,0) (1,1)
        u, v = (np.array([2.0 / 3.0]), np.array([1.0 / 3.0])) if kind == "tri" else (np.array([0.5]), np.array([0.5]))
        out[kind] = patches.evaluate(u, v)[:, 0]
    return out


def edge_gaps(model):
    """Largest gap between the curves of patches sharing a mesh edge, and edge use counts.

    Two patches sharing the end nodes of an edge differ only in c there, and the gap
    between x0 + (d - c_a) t + c_a t^2 and the same with c_b is |c_a - c_b| t (1 - t),
    largest at t = 1/2: |c_a - c_b| / 4.  Returns (max_gap, boundary_edges, nonmanifold_edges).
    """
    keys, cs = [], []
    for kind in model.KINDS:
        b = model.blocks[kind]
        if not len(b["conn"]):
            continue
        pairs = TRI_EDGES if kind == "tri" else QUAD_EDGES
        for e, (i, j) in enumerate(pairs):
            a, z = b["conn"][:, i], b["conn"][:, j]
            keys.append(np.stack([np.minimum(a, z), np.maximum(a, z)], axis=1))
            cs.append(b["c"][:, e])
    if not keys:
        return 0.0, 0, 0
    keys = np.concatenate(keys)
    cs = np.concatenate(cs)
    # the collapsed side of an apex quad [P, B, C, P] is a point, not an edge
    real = keys[:, 0] != keys[:, 1]
    keys, cs = keys[real], cs[real]
    if not len(keys):
        return 0.0, 0, 0
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    order = np.argsort(inverse, kind="stable")
    sorted_inv = inverse[order]
    first = np.concatenate([[True], sorted_inv[1:] != sorted_inv[:-1]])
    # compare every use of an edge with the first use of the same edge
    ref = np.repeat(order[first], counts)
    gap = float(np.linalg.norm(cs[order] - cs[ref], axis=1).max(initial=0.0) / 4.0)
    return gap, int((counts == 1).sum()), int((counts > 2).sum())


def orientation_errors(model):
    """Count patch corners whose patch normal points against (or is not defined at) the
    corner normal; also the largest angle between them, which is 0 for exact data."""
    bad, worst = 0, 0.0
    corners = {"tri": (np.array([0.0, 1.0, 1.0]), np.array([0.0, 0.0, 1.0])),
               "quad": (np.array([0.0, 1.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 1.0]))}
    for kind in model.KINDS:
        p = model.patches(kind)
        if len(p) == 0:
            continue
        # evaluate slightly inside each corner: a collapsed (pole) corner has no normal itself
        u, v = corners[kind]
        cu, cv = 0.98 * u + 0.02 * u.mean(), 0.98 * v + 0.02 * v.mean()
        if kind == "tri":
            cu, cv = 0.98 * u + 0.02 * (2 / 3), 0.98 * v + 0.02 * (1 / 3)
        _, _, _, n = p.evaluate(cu, cv, derivatives=True)
        dots = np.einsum("pkd,pkd->pk", n, p.normals)
        bad += int((dots <= 0).sum())
        worst = max(worst, float(angle_deg(n, p.normals).max(initial=0.0)))
    return bad, worst
