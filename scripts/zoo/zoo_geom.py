"""Geometry of the zoo's rooms: triangle meshes built from the shape specs of a scene
description, per-vertex albedo textures, and PLY reading/writing.

World frame: metres, z up, floor at z = 0. Every shape builds its own vertex block (vertices
are never shared between objects). Faces are counter-clockwise seen from the side their
normal points to: outwards for closed solids, into the room for walls, floor and ceiling, and
into the room for emitting panels (Mitsuba's area emitters emit along the face normal only).
"""
import math
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ASSETS = os.path.join(HERE, "assets")

DEFAULT_CELL = 0.25     # max edge of the triangles of planar parts (textures are sampled per vertex)


# ---------------------------------------------------------------------------
# PLY
# ---------------------------------------------------------------------------
def write_ply_mesh(path, V, F, object_id=None, vertex_props=None, face_props=None):
    """Binary little-endian PLY: float x y z (+ float vertex_props), faces
    `list uchar int vertex_indices` (+ `int object_id`) (+ float face_props).
    vertex_props / face_props: list of (name, array) with one value per vertex / face."""
    V = np.asarray(V, np.float32)
    F = np.asarray(F, np.int32)
    vertex_props = vertex_props or []
    face_props = face_props or []
    head = ["ply", "format binary_little_endian 1.0", "comment written by matfusion scripts/zoo",
            f"element vertex {len(V)}", "property float x", "property float y", "property float z"]
    head += [f"property float {n}" for n, _ in vertex_props]
    head += [f"element face {len(F)}", "property list uchar int vertex_indices"]
    if object_id is not None:
        head.append("property int object_id")
    head += [f"property float {n}" for n, _ in face_props]
    head.append("end_header")
    vt = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")] + [(n, "<f4") for n, _ in vertex_props]
    vd = np.zeros(len(V), dtype=vt)
    vd["x"], vd["y"], vd["z"] = V[:, 0], V[:, 1], V[:, 2]
    for n, a in vertex_props:
        vd[n] = a
    ft = [("n", "u1"), ("i", "<i4", (3,))]
    if object_id is not None:
        ft.append(("object_id", "<i4"))
    ft += [(n, "<f4") for n, _ in face_props]
    fd = np.zeros(len(F), dtype=ft)
    fd["n"] = 3
    fd["i"] = F
    if object_id is not None:
        fd["object_id"] = object_id
    for n, a in face_props:
        fd[n] = a
    with open(path, "wb") as f:
        f.write(("\n".join(head) + "\n").encode("ascii"))
        f.write(vd.tobytes())
        f.write(fd.tobytes())


def read_ply_mesh(path):
    """Reads a binary little-endian PLY of float x y z vertices and triangle faces (the
    files write_ply_mesh writes without extra properties)."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    head = data[:end].decode("ascii").splitlines()
    nv = int(next(l for l in head if l.startswith("element vertex")).split()[2])
    nf = int(next(l for l in head if l.startswith("element face")).split()[2])
    V = np.frombuffer(data, "<f4", nv * 3, end).reshape(nv, 3)
    fd = np.frombuffer(data, [("n", "u1"), ("i", "<i4", (3,))], nf, end + nv * 12)
    assert (fd["n"] == 3).all()
    return V.astype(np.float64), fd["i"].astype(np.int64)


_PLY_TYPES = {"float": "<f4", "float32": "<f4", "double": "<f8", "int": "<i4", "int32": "<i4", "uint": "<u4",
              "uchar": "u1", "uint8": "u1", "char": "i1", "short": "<i2", "ushort": "<u2"}


def read_ply_full(path):
    """Reads a binary little-endian triangle PLY with scalar vertex properties and faces of
    `list uchar int vertex_indices` followed by scalar properties (what write_ply_mesh
    writes). Returns (vertex structured array, face indices (m, 3), face structured array)."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    elems, cur = [], None
    for line in data[:end].decode("ascii").splitlines():
        w = line.split()
        if w[:1] == ["format"] and w[1] != "binary_little_endian":
            raise ValueError("only binary_little_endian PLY is read here")
        if w[:1] == ["element"]:
            cur = [w[1], int(w[2]), []]
            elems.append(cur)
        elif w[:1] == ["property"]:
            if w[1] == "list":
                if (w[2], w[3]) != ("uchar", "int"):
                    raise ValueError("faces must be list uchar int")
                cur[2].append(("n", "u1"))
                cur[2].append((w[4], "<i4", (3,)))
            else:
                cur[2].append((w[2], _PLY_TYPES[w[1]]))
    pos, out = end, {}
    for name, n, props in elems:
        dt = np.dtype(props)
        out[name] = np.frombuffer(data, dt, n, pos)
        pos += n * dt.itemsize
    if pos != len(data):
        raise ValueError(f"{path}: {len(data) - pos} trailing bytes")
    f = out["face"]
    assert (f["n"] == 3).all()
    return out["vertex"], f["vertex_indices"].astype(np.int64), f


# ---------------------------------------------------------------------------
# primitives (each returns V (n,3) float64, F (m,3) int64)
# ---------------------------------------------------------------------------
def merge(parts):
    Vs, Fs, off = [], [], 0
    for V, F in parts:
        Vs.append(V)
        Fs.append(F + off)
        off += len(V)
    return np.concatenate(Vs), np.concatenate(Fs)


def grid_quad(o, u, v, cell=DEFAULT_CELL):
    """Parallelogram o + s u + t v (s, t in [0,1]) split into a grid of at most `cell`-sized
    quads, two triangles each; the normal is along u x v."""
    o, u, v = (np.asarray(a, np.float64) for a in (o, u, v))
    nu = max(1, int(math.ceil(np.linalg.norm(u) / cell - 1e-9)))
    nv = max(1, int(math.ceil(np.linalg.norm(v) / cell - 1e-9)))
    s, t = np.meshgrid(np.arange(nu + 1) / nu, np.arange(nv + 1) / nv, indexing="ij")
    V = o + s.reshape(-1, 1) * u + t.reshape(-1, 1) * v
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V, F


def rect_union(rects, z, up=True, cell=DEFAULT_CELL):
    """Floor (up=True, normal +z) or ceiling (normal -z) over a union of axis-aligned
    rectangles [x0, y0, x1, y1] whose corners lie on a `cell` grid: one shared grid, so the
    union is watertight without T-junctions."""
    rects = np.asarray(rects, np.float64)
    x0, y0 = rects[:, 0].min(), rects[:, 1].min()
    x1, y1 = rects[:, 2].max(), rects[:, 3].max()
    nx, ny = int(round((x1 - x0) / cell)), int(round((y1 - y0) / cell))
    xs, ys = x0 + np.arange(nx + 1) * (x1 - x0) / nx, y0 + np.arange(ny + 1) * (y1 - y0) / ny
    gi, gj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    cxs, cys = (xs[gi] + xs[gi + 1]) / 2, (ys[gj] + ys[gj + 1]) / 2
    inside = np.zeros(gi.shape, bool)
    for r in rects:
        inside |= (cxs > r[0]) & (cxs < r[2]) & (cys > r[1]) & (cys < r[3])
    vid = lambda i, j: i * (ny + 1) + j  # noqa: E731
    F = []
    for i, j in zip(gi[inside], gj[inside]):
        a, b, c, d = vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)
        if up:
            F += [[a, b, c], [a, c, d]]
        else:
            F += [[a, c, b], [a, d, c]]
    F = np.array(F, np.int64)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.full(X.size, float(z))], -1)
    used = np.unique(F)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def yaw_matrix(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def box(center, size, yaw=0.0, cell=DEFAULT_CELL):
    """Closed box, outward normals, rotated by `yaw` degrees about z."""
    c = np.asarray(center, np.float64)
    h = np.asarray(size, np.float64) / 2
    R = yaw_matrix(yaw)
    e = [R[:, k] for k in range(3)]
    parts = []
    for a in range(3):
        b, d = (a + 1) % 3, (a + 2) % 3       # e_b x e_d = e_a
        for s in (1.0, -1.0):
            u, v = (2 * h[b] * e[b], 2 * h[d] * e[d]) if s > 0 else (2 * h[d] * e[d], 2 * h[b] * e[b])
            o = c + s * h[a] * e[a] - h[b] * e[b] - h[d] * e[d]
            parts.append(grid_quad(o, u, v, cell))
    return merge(parts)


def table(center, size, height, top=0.04, leg=0.05, yaw=0.0, cell=DEFAULT_CELL):
    """Table: a top slab (its upper face at `height`) and four square legs, one object."""
    cx, cy = center[0], center[1]
    sx, sy = size
    R = yaw_matrix(yaw)
    parts = [box([cx, cy, height - top / 2], [sx, sy, top], yaw, cell)]
    for dx in (-1, 1):
        for dy in (-1, 1):
            p = R @ np.array([dx * (sx / 2 - leg), dy * (sy / 2 - leg), 0.0])
            parts.append(box([cx + p[0], cy + p[1], (height - top) / 2], [leg, leg, height - top], yaw, cell))
    return merge(parts)


def shelf(center, size, boards=3, thick=0.025, yaw=0.0, cell=DEFAULT_CELL):
    """Open shelf (concave): two sides, a back panel at local +y, bottom, top and
    `boards` - 2 intermediate boards; its open front faces local -y."""
    cx, cy = center[0], center[1]
    w, d, h = size
    R = yaw_matrix(yaw)

    def part(lx, ly, lz, sx, sy, sz):
        p = R @ np.array([lx, ly, 0.0])
        return box([cx + p[0], cy + p[1], lz], [sx, sy, sz], yaw, cell)

    parts = [part(-w / 2 + thick / 2, 0, h / 2, thick, d, h), part(w / 2 - thick / 2, 0, h / 2, thick, d, h),
             part(0, d / 2 - thick / 2, h / 2, w - 2 * thick, thick, h)]
    for k in range(boards):
        z = thick / 2 + k * (h - thick) / (boards - 1)
        parts.append(part(0, -thick / 2, z, w - 2 * thick, d - thick, thick))
    return merge(parts)


def shelf_board_tops(center, size, boards=3, thick=0.025):
    """Heights of the upper faces of a shelf's boards (where objects can rest)."""
    h = size[2]
    return [k * (h - thick) / (boards - 1) + thick for k in range(boards)]


def _ring(r, z, n):
    a = 2 * math.pi * np.arange(n) / n
    return np.stack([r * np.cos(a), r * np.sin(a), np.full(n, float(z))], -1)


def _band(r0, z0, r1, z1, n, outward=True):
    """Surface between ring (r0, z0) and ring (r1, z1); normal away from the axis when
    outward (for a side wall), else towards it."""
    V = np.concatenate([_ring(r0, z0, n), _ring(r1, z1, n)])
    i = np.arange(n)
    j = (i + 1) % n
    F = np.concatenate([np.stack([i, j, j + n], -1), np.stack([i, j + n, i + n], -1)])
    if not outward:
        F = F[:, [0, 2, 1]]
    return V, F


def _disc(r, z, n, up=True):
    V = np.concatenate([[[0.0, 0.0, float(z)]], _ring(r, z, n)])
    i = np.arange(n) + 1
    j = (np.arange(n) + 1) % n + 1
    F = np.stack([np.zeros(n, np.int64), i, j], -1)
    if not up:
        F = F[:, [0, 2, 1]]
    return V, F


def _split_band(r, z0, z1, n, outward, cell):
    k = max(1, int(math.ceil((z1 - z0) / cell - 1e-9)))
    zs = np.linspace(z0, z1, k + 1)
    return merge([_band(r, zs[i], r, zs[i + 1], n, outward) for i in range(k)])


def cylinder(center, radius, height, segments=32, cell=DEFAULT_CELL):
    """Closed cylinder standing on center (its bottom centre)."""
    c = np.asarray(center, np.float64)
    V, F = merge([_split_band(radius, 0, height, segments, True, cell),
                  _disc(radius, 0, segments, up=False), _disc(radius, height, segments, up=True)])
    return V + c, F


def cup(center, radius, height, thick=0.004, segments=32):
    """Open cup (concave): outer wall, bottom, inner wall and inner floor, rim ring."""
    c = np.asarray(center, np.float64)
    ri = radius - thick
    V, F = merge([_band(radius, 0, radius, height, segments, True),
                  _disc(radius, 0, segments, up=False),
                  _band(ri, thick, ri, height, segments, False),
                  _disc(ri, thick, segments, up=True),
                  _rim(ri, radius, height, segments)])
    return V + c, F


def _rim(ri, ro, z, n):
    V = np.concatenate([_ring(ri, z, n), _ring(ro, z, n)])
    i = np.arange(n)
    j = (i + 1) % n
    F = np.concatenate([np.stack([i, j + n, j], -1), np.stack([i, i + n, j + n], -1)])
    return V, F


def icosphere(center, radius, subdiv=3):
    t = (1 + 5 ** 0.5) / 2
    V = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    F = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
         [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    V = [np.array(v, np.float64) / np.linalg.norm(v) for v in V]
    for _ in range(subdiv):
        cache, F2 = {}, []

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = V[a] + V[b]
                V.append(m / np.linalg.norm(m))
                cache[key] = len(V) - 1
            return cache[key]
        for a, b, c in F:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            F2 += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        F = F2
    return np.array(V) * radius + np.asarray(center, np.float64), np.array(F, np.int64)


_asset_cache = {}


def asset_mesh(name, center, height, yaw=0.0):
    """A scanned mesh from assets/ (y-up scans turned z-up), scaled to `height`, its lowest
    point on center[2] and its bounding-box centre over (center[0], center[1])."""
    if name not in _asset_cache:
        V, F = read_ply_mesh(os.path.join(ASSETS, name + ".ply"))
        V = V[:, [0, 2, 1]] * np.array([1, -1, 1])       # y-up -> z-up (a proper rotation)
        # orient faces outwards: positive signed volume
        vol = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum()
        if vol < 0:
            F = F[:, [0, 2, 1]]
        lo, hi = V.min(0), V.max(0)
        V = (V - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])) / (hi[2] - lo[2])
        _asset_cache[name] = (V, F)
    V, F = _asset_cache[name]
    return (yaw_matrix(yaw) @ (V * height).T).T + np.asarray(center, np.float64), F.copy()


def asset_extent(name, height):
    """Horizontal (x, y) size of an asset scaled to `height` (before yaw)."""
    V, _ = asset_mesh(name, [0, 0, 0], height)
    return V[:, :2].max(0) - V[:, :2].min(0)


def build_shape(s):
    """Triangle mesh (V, F) of one shape spec from a scene description."""
    t = s["type"]
    cell = s.get("cell", DEFAULT_CELL)
    if t == "quad":
        return grid_quad(s["origin"], s["u"], s["v"], cell)
    if t == "rect_union":
        return rect_union(s["rects"], s["z"], s["up"], cell)
    if t == "box":
        return box(s["center"], s["size"], s.get("yaw", 0.0), cell)
    if t == "table":
        return table(s["center"], s["size"], s["height"], s.get("top", 0.04), s.get("leg", 0.05),
                     s.get("yaw", 0.0), cell)
    if t == "shelf":
        return shelf(s["center"], s["size"], s.get("boards", 3), s.get("thick", 0.025), s.get("yaw", 0.0), cell)
    if t == "cylinder":
        return cylinder(s["center"], s["radius"], s["height"], s.get("segments", 32), cell)
    if t == "cup":
        return cup(s["center"], s["radius"], s["height"], s.get("thick", 0.004), s.get("segments", 32))
    if t == "sphere":
        return icosphere(s["center"], s["radius"], s.get("subdiv", 3))
    if t == "mesh":
        return asset_mesh(s["asset"], s["center"], s["height"], s.get("yaw", 0.0))
    raise ValueError(f"unknown shape type {t!r}")


# ---------------------------------------------------------------------------
# textures: smooth albedo patterns evaluated at the vertices
# ---------------------------------------------------------------------------
def texture_factor(tex, P):
    """Multiplicative albedo factor (n, 3) at points P (n, 3) for a texture spec:
      stripes:  1 + amp_c sin(2 pi (p . dir) / period + phase)
      gradient: 1 + amp_c clip((p - origin) . dir / length, -1, 1)
      blotches: 1 + amp_c mean_k cos(2 pi (p . dir_k) / period_k + phase_k)
    with per-channel amplitudes amp (<= 0.3) and periods / lengths >= 0.5 m."""
    P = np.asarray(P, np.float64)
    amp = np.asarray(tex["amp"], np.float64).reshape(1, 3)
    t = tex["type"]
    if t == "stripes":
        g = np.sin(2 * np.pi * (P @ np.asarray(tex["dir"])) / tex["period"] + tex["phase"])
    elif t == "gradient":
        g = np.clip((P - np.asarray(tex["origin"])) @ np.asarray(tex["dir"]) / tex["length"], -1, 1)
    elif t == "blotches":
        g = np.zeros(len(P))
        for d, per, ph in zip(tex["dirs"], tex["periods"], tex["phases"]):
            g += np.cos(2 * np.pi * (P @ np.asarray(d)) / per + ph)
        g /= len(tex["dirs"])
    else:
        raise ValueError(f"unknown texture {t!r}")
    return 1.0 + amp * g[:, None]


ALBEDO_MIN, ALBEDO_MAX = 0.03, 0.9


def vertex_albedo(material, V):
    """True per-vertex linear albedo (n, 3): the base colour, times the texture factor for a
    textured material, clipped to [0.03, 0.9]; zero for emitters."""
    if material["model"] == "emitter":
        return np.zeros((len(V), 3))
    base = np.asarray(material["albedo"], np.float64).reshape(1, 3)
    if material.get("texture"):
        return np.clip(base * texture_factor(material["texture"], V), ALBEDO_MIN, ALBEDO_MAX)
    return np.repeat(base, len(V), 0)


def face_areas(V, F):
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
