# SPDX-License-Identifier: LGPL-2.1-or-later
"""Node-count planning per CAD edge, pure Python (no FreeCAD, no gmsh).

A conforming mesh needs one element count per CAD edge; a structured (transfinite) face
needs equal counts on opposite sides.  Opposite sides are tied into classes by union-find,
so a count travels along chains and rings of structured faces; each class takes the largest
count any member asks for, rounded up to the multiple its faces need (a periodic face that
is split in halves before meshing needs even counts).

Face description (one dict per face):
    index        face number (any hashable; FreeCAD's 1-based FaceN in this workbench)
    edges        edge ids in cyclic boundary order; a seam edge appears twice
    structured   True if the face is to get a structured grid
    multiples    optional (m0, m1): counts of direction 0 (sides 0 and 2) and direction 1
                 (sides 1 and 3) must be multiples of these
    apex         optional, 3-sided faces: corner k (start of side k) where the grid
                 collapses; sides k-1 and k are then tied (gmsh's transfinite triangle needs
                 the two sides meeting at its first corner to be equal)

A structured face must have 3 or 4 sides; other faces are treated as unstructured.
"""


# triangles of a free mesh of element size h per h^2 of area (equilateral ones: 4/sqrt(3),
# about 2.3); quads are about half as many, so this is the upper estimate
FREE_ELEMENTS_PER_AREA = 2.3


def free_mesh_elements(area, size):
    """Elements a free mesh of element size `size` puts on `area` (an estimate)."""
    return FREE_ELEMENTS_PER_AREA * area / (size * size)


class PlanError(ValueError):
    """The face description is inconsistent (unknown edge, bad multiple, ...)."""


class _UnionFind:
    def __init__(self):
        self.parent = {}
        self.members = {}

    def find(self, x):
        if x not in self.parent:
            self.parent[x] = x
            self.members[x] = [x]
        root = x
        while self.parent[root] != root:
            root = self.parent[root]
        while self.parent[x] != root:      # path compression
            self.parent[x], x = root, self.parent[x]
        return root

    def union(self, a, b):
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return ra
        if len(self.members[ra]) < len(self.members[rb]):
            ra, rb = rb, ra
        self.parent[rb] = ra
        self.members[ra].extend(self.members.pop(rb))
        return ra


def is_structurable(face):
    """True if the face asks for a structured grid and has 3 or 4 sides."""
    return bool(face.get("structured")) and len(face["edges"]) in (3, 4)


def _lcm(a, b):
    x, y = a, b
    while y:
        x, y = y, x % y
    return a * b // x


def _round_up(n, m):
    return ((n + m - 1) // m) * m


def choose_apex(face, counts):
    """Corner k of a 3-sided face whose two sides (k-1 and k) carry equal counts (the first
    such corner), or None if there is none."""
    e = face["edges"]
    for k in range(3):
        if counts[e[k - 1]] == counts[e[k]]:
            return k
    return None


def plan_edge_counts(faces, requested, face_requests=None, default=1):
    """{edge_id: n_elements} for every edge of `faces`.

    requested: {edge_id: minimum elements}; face_requests: {face index: (n0, n1)} minimum
    counts per direction of a structured face (direction 0 = sides 0 and 2, direction 1 =
    sides 1 and 3; on a 3-sided face direction 0 = the two sides at the apex, direction 1
    = the side opposite it).  Edges without a request get `default`.

    Guarantees: one count per edge (the largest asked by any face); on every structured
    4-sided face opposite sides equal; on every structured 3-sided face the two sides at
    its apex equal (see choose_apex); all counts >= 1 and multiples as asked."""
    face_requests = face_requests or {}
    uf = _UnionFind()
    minimum = {}
    multiple = {}

    def ask(edge, n):
        minimum[edge] = max(minimum.get(edge, default), int(n))

    edges_seen = set()
    for f in faces:
        for e in f["edges"]:
            uf.find(e)
            edges_seen.add(e)
    for e, n in requested.items():
        if e not in edges_seen:
            raise PlanError("edge %r has a requested count but belongs to no face" % (e,))
        if int(n) < 1:
            raise PlanError("edge %r: requested count %r is below 1" % (e, n))
        ask(e, n)

    tri_pending = []
    for f in faces:
        if not is_structurable(f):
            continue
        e = f["edges"]
        req = face_requests.get(f["index"])
        mult = f.get("multiples") or (1, 1)
        if any(int(m) < 1 for m in mult):
            raise PlanError("face %r: multiples %r must be >= 1" % (f["index"], mult))
        if len(e) == 4:
            for a, b, d in ((e[0], e[2], 0), (e[1], e[3], 1)):
                uf.union(a, b)
                if req is not None:
                    ask(a, req[d])
                    ask(b, req[d])
                for x in (a, b):
                    multiple[x] = _lcm(multiple.get(x, 1), int(mult[d]))
        else:
            tri_pending.append(f)

    # 3-sided faces: tie the two sides at the apex; if none is given, prefer sides already
    # tied, else the pair whose current counts are closest (least growth)
    def class_count(x):
        return max(minimum.get(y, default) for y in uf.members[uf.find(x)])

    for f in tri_pending:
        e = f["edges"]
        k = f.get("apex")
        if k is None:
            tied = [j for j in range(3) if uf.find(e[j - 1]) == uf.find(e[j])]
            if tied:
                k = tied[0]
            else:
                k = min(range(3), key=lambda j: (abs(class_count(e[j - 1]) - class_count(e[j])), j))
        uf.union(e[k - 1], e[k])
        req = face_requests.get(f["index"])
        mult = f.get("multiples") or (1, 1)
        if req is not None:
            ask(e[k - 1], req[0])
            ask(e[k], req[0])
            ask(e[(k + 1) % 3], req[1])
        for x, d in ((e[k - 1], 0), (e[k], 0), (e[(k + 1) % 3], 1)):
            multiple[x] = _lcm(multiple.get(x, 1), int(mult[d]))

    classes = {}
    for x in edges_seen:
        classes.setdefault(uf.find(x), []).append(x)
    counts = {}
    for members in classes.values():
        n = max(minimum.get(x, default) for x in members)
        m = 1
        for x in members:
            m = _lcm(m, multiple.get(x, 1))
        n = max(_round_up(int(n), m), m)
        for x in members:
            counts[x] = n
    return counts


def check_counts(faces, counts):
    """List of one-line problems of `counts` against the structured faces (empty if fine)."""
    problems = []
    for f in faces:
        if not is_structurable(f):
            continue
        e = f["edges"]
        missing = [x for x in e if x not in counts]
        if missing:
            problems.append("face %r: no count for edges %r" % (f["index"], missing))
            continue
        if len(e) == 4:
            for a, b in ((e[0], e[2]), (e[1], e[3])):
                if counts[a] != counts[b]:
                    problems.append("face %r: opposite edges %r and %r have %d and %d elements"
                                    % (f["index"], a, b, counts[a], counts[b]))
        elif f.get("apex") is not None:
            k = f["apex"]
            if counts[e[k - 1]] != counts[e[k]]:
                problems.append("face %r: edges %r and %r at the apex have %d and %d elements"
                                % (f["index"], e[k - 1], e[k], counts[e[k - 1]], counts[e[k]]))
        elif choose_apex(f, counts) is None:
            problems.append("face %r: no two sides of the 3-sided face have equal counts %r"
                            % (f["index"], [counts[x] for x in e]))
        mult = f.get("multiples") or (1, 1)
        sides = ((0, 2), (1, 3)) if len(e) == 4 else ()
        for d, pos in enumerate(sides):
            for p in pos:
                if counts[e[p]] % int(mult[d]):
                    problems.append("face %r: edge %r count %d is not a multiple of %d"
                                    % (f["index"], e[p], counts[e[p]], mult[d]))
    return problems
