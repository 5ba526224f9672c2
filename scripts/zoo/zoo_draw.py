"""Drawing a zoo scene: the complete, JSON-serialisable description of one room (room,
objects, materials, emitters, camera walk, held-out views, render settings), deterministic
from a seed (numpy's PCG64 through default_rng(seed)) or from a named preset.

Nothing here renders: zoo_render.py turns a description into Mitsuba scenes and files.
"""
import math

import numpy as np

import zoo_geom as geom

# Generator versions: 1 = the walks look at the furniture only (z00_reported, z01, z02, z10);
# 2 = a share of the frames look up and sideways at the ceiling, close-ups of small objects,
# held-out views at 512 spp and their diffuse-only versions at 256 spp.
VERSION = 2
GENERATORS = {1: "matfusion scripts/zoo/zoo.py v1 (Mitsuba 3 renders)",
              2: "matfusion scripts/zoo/zoo.py v2 (Mitsuba 3 renders; walks look up at the ceiling)"}
GENERATOR = GENERATORS[VERSION]

DEFAULT_RENDERS = {
    1: {"width": 256, "height": 192, "frames": 40, "spp": 256, "holdout_spp": 1024,
        "holdout_views": 4, "max_depth": 12, "rr_depth": 5},
    2: {"width": 256, "height": 192, "frames": 40, "spp": 256, "holdout_spp": 512, "holdout_diffuse_spp": 256,
        "holdout_views": 4, "max_depth": 12, "rr_depth": 5},
}
DEFAULT_RENDER = DEFAULT_RENDERS[VERSION]

# Glossy lobe classes (roughness range, specular range): a weak sharp lobe, strong broad, ...
LOBES = {
    "weak_sharp": ((0.15, 0.25), (0.4, 0.6)),
    "strong_sharp": ((0.05, 0.15), (0.7, 1.0)),
    "strong_broad": ((0.5, 0.8), (0.8, 1.0)),
    "medium": ((0.3, 0.5), (0.3, 0.8)),
    "weak_broad": ((0.5, 0.8), (0.2, 0.45)),
}
TINTS = {"neutral": (1.0, 1.0, 1.0), "warm": (1.0, 0.82, 0.6), "cool": (0.82, 0.92, 1.08),
         "daylight": (0.9, 0.97, 1.05)}


def r3(v):
    """Rounds floats (nested) to 4 decimals so that the description prints compactly."""
    if isinstance(v, (list, tuple, np.ndarray)):
        return [r3(x) for x in v]
    if isinstance(v, (float, np.floating)):
        return round(float(v), 4)
    if isinstance(v, np.integer):
        return int(v)
    return v


def snap(x, step=0.25):
    return round(x / step) * step


# ---------------------------------------------------------------------------
# colours
# ---------------------------------------------------------------------------
def draw_colour(rng, value, sat):
    """An albedo (linear RGB) of brightness ~value and saturation sat in [0, 1], each
    channel inside [0.03, 0.9]."""
    hue = rng.uniform(0, 1)
    k = np.array([0.0, 2 / 3, 1 / 3])
    rgb = np.clip(np.abs(((hue + k) % 1.0) * 6 - 3) - 1, 0, 1)     # hsv hue with V = 1, S = 1
    c = value * (1 - sat + sat * rgb) / max(1e-6, (1 - sat + sat * rgb).mean())
    return [float(x) for x in np.clip(c, geom.ALBEDO_MIN, geom.ALBEDO_MAX)]


def draw_texture(rng, kind_hint):
    """A smooth albedo pattern (period >= 0.5 m, amplitude <= 30 %)."""
    t = rng.choice(["stripes", "gradient", "blotches"])
    amp = rng.uniform(0.15, 0.3) * rng.uniform(0.7, 1.0, 3)
    d = rng.normal(size=3)
    if kind_hint in ("floor", "ceiling"):
        d[2] = 0.0
    d /= np.linalg.norm(d)
    if t == "stripes":
        return {"type": t, "amp": r3(amp), "dir": r3(d), "period": r3(rng.uniform(0.5, 1.5)),
                "phase": r3(rng.uniform(0, 2 * np.pi))}
    if t == "gradient":
        return {"type": t, "amp": r3(amp), "dir": r3(d), "length": r3(rng.uniform(0.8, 2.5)),
                "origin": r3(rng.uniform([0, 0, 0], [4, 4, 2.5]))}
    dirs = rng.normal(size=(3, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return {"type": t, "amp": r3(amp), "dirs": r3(dirs), "periods": r3(rng.uniform(0.6, 1.6, 3)),
            "phases": r3(rng.uniform(0, 2 * np.pi, 3))}


def diffuse(albedo, texture=None):
    return {"model": "diffuse", "albedo": r3(albedo), "roughness": 1.0, "specular": 0.0,
            "texture": texture, "emission": None}


def glossy(model, albedo, roughness, specular, lobe=None):
    return {"model": model, "albedo": r3(albedo), "roughness": r3(roughness), "specular": r3(specular),
            "texture": None, "emission": None, "lobe": lobe}


def emitter(radiance, tint):
    e = np.array(TINTS[tint]) * radiance
    return {"model": "emitter", "albedo": [0.0, 0.0, 0.0], "roughness": 1.0, "specular": 0.0,
            "texture": None, "emission": r3(e), "radiance": r3(radiance), "tint": tint}


# ---------------------------------------------------------------------------
# the room and its 2D free space
# ---------------------------------------------------------------------------
def outline_of(rects):
    """Counter-clockwise outline of a box [[0,0,X,Y]] or of the L [[0,0,X,Y1],[0,Y1,X2,Y]]."""
    if len(rects) == 1:
        _, _, X, Y = rects[0]
        return [[0, 0], [X, 0], [X, Y], [0, Y]]
    (_, _, X, Y1), (_, _, X2, Y) = rects
    return [[0, 0], [X, 0], [X, Y1], [X2, Y1], [X2, Y], [0, Y]]


def in_rects(rects, P, margin=0.0):
    """Points P (n, 2) inside the union of rects, at least `margin` from its boundary
    (tested on 8 points of the circle of radius margin)."""
    P = np.asarray(P, np.float64).reshape(-1, 2)

    def inside(Q):
        ok = np.zeros(len(Q), bool)
        for r in rects:
            ok |= (Q[:, 0] > r[0]) & (Q[:, 0] < r[2]) & (Q[:, 1] > r[1]) & (Q[:, 1] < r[3])
        return ok
    ok = inside(P)
    if margin > 0:
        for a in np.arange(8) * np.pi / 4:
            ok &= inside(P + margin * np.array([np.cos(a), np.sin(a)]))
    return ok


def in_footprint(fp, P, margin=0.0):
    """Points P (n, 2) inside a rotated rectangle footprint {center, size, yaw} grown by margin."""
    P = np.asarray(P, np.float64).reshape(-1, 2) - np.asarray(fp["center"][:2])
    c, s = math.cos(math.radians(fp["yaw"])), math.sin(math.radians(fp["yaw"]))
    lx, ly = P[:, 0] * c + P[:, 1] * s, -P[:, 0] * s + P[:, 1] * c
    return (np.abs(lx) < fp["size"][0] / 2 + margin) & (np.abs(ly) < fp["size"][1] / 2 + margin)


def footprint_corners(fp):
    c, s = math.cos(math.radians(fp["yaw"])), math.sin(math.radians(fp["yaw"]))
    hx, hy = fp["size"][0] / 2, fp["size"][1] / 2
    L = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy], [0, 0]])
    return np.stack([L[:, 0] * c - L[:, 1] * s, L[:, 0] * s + L[:, 1] * c], -1) + np.asarray(fp["center"][:2])


def footprints_overlap(a, b, gap):
    """Conservative overlap test of two rotated rectangles grown by gap (sampled edges)."""
    def edge_pts(fp):
        C = footprint_corners(fp)[:4]
        t = np.linspace(0, 1, 9)[:, None]
        return np.concatenate([C[k] + t * (C[(k + 1) % 4] - C[k]) for k in range(4)] + [footprint_corners(fp)[4:]])
    return in_footprint(a, edge_pts(b), gap).any() or in_footprint(b, edge_pts(a), gap).any()


# ---------------------------------------------------------------------------
# cameras
# ---------------------------------------------------------------------------
def look_at_pose(pos, target, roll_deg=0.0):
    """OpenCV camera-to-world 4x4 (x right, y down, z forward) at pos looking at target,
    world z up, rolled by roll_deg about the optical axis."""
    pos, target = np.asarray(pos, np.float64), np.asarray(target, np.float64)
    z = target - pos
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    x, y = c * x + s * y, -s * x + c * y
    C = np.eye(4)
    C[:3, 0], C[:3, 1], C[:3, 2], C[:3, 3] = x, y, z, pos
    return C


def intrinsics(width, height, fov_x_deg):
    fx = width / (2 * math.tan(math.radians(fov_x_deg) / 2))
    return {"w": width, "h": height, "fx": fx, "fy": fx, "cx": (width - 1) / 2, "cy": (height - 1) / 2}


def in_frustum(P, poses, K, near=0.05):
    """(n_poses, n) bool: point P projects inside the image of the pose (no occlusion test)."""
    P = np.asarray(P, np.float64)
    out = []
    for C in poses:
        C = np.asarray(C, np.float64).reshape(4, 4)
        Q = (P - C[:3, 3]) @ C[:3, :3]
        z = Q[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = K["fx"] * Q[:, 0] / z + K["cx"]
            v = K["fy"] * Q[:, 1] / z + K["cy"]
        out.append((z > near) & (u > -0.5) & (u < K["w"] - 0.5) & (v > -0.5) & (v < K["h"] - 0.5))
    return np.array(out)


def catmull_rom(P, n):
    """n points on the centripetal-free (uniform) Catmull-Rom spline through rows of P,
    with the end points repeated; returns the points and their spline parameter."""
    P = np.asarray(P, np.float64)
    Q = np.concatenate([P[:1], P, P[-1:]])
    u = np.linspace(0, len(P) - 1, n)
    k = np.minimum(u.astype(int), len(P) - 2)
    t = (u - k)[:, None]
    p0, p1, p2, p3 = Q[k], Q[k + 1], Q[k + 2], Q[k + 3]
    pts = 0.5 * ((2 * p1) + (-p0 + p2) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t ** 2
                 + (-p0 + 3 * p1 - 3 * p2 + p3) * t ** 3)
    return pts, u


def smooth_noise(rng, n, amp, waves=3):
    """Smooth 1-D jitter: a sum of sinusoids of random frequency and phase, |x| <= amp."""
    t = np.linspace(0, 1, n)
    x = np.zeros(n)
    for _ in range(waves):
        x += np.sin(2 * np.pi * (rng.uniform(0.5, 3.0) * t + rng.uniform(0, 1)))
    return amp * x / waves


# ---------------------------------------------------------------------------
# the builder
# ---------------------------------------------------------------------------
class Scene:
    """Accumulates objects with ids 1..n, their footprints (floor objects) and the surfaces
    that other objects can rest on."""

    def __init__(self, rng, rects, height):
        self.rng = rng
        self.rects = [r3(r) for r in rects]
        self.height = float(height)
        self.objects = []
        self.footprints = []          # (object id, footprint) of things standing on the floor
        self.supports = []            # dicts: id, center(2), size(2), yaw, z, items [(xy, radius)]
        self.wall_items = []          # (wall index, t0, t1, z0, z1) occupied intervals on walls
        self.features = {}

    def add(self, name, kind, shape, material, rests_on=None, **extra):
        o = {"id": len(self.objects) + 1, "name": name, "kind": kind, "shape": r3_shape(shape),
             "material": material, "rests_on": rests_on}
        o.update(extra)
        self.objects.append(o)
        return o

    # -- the room ----------------------------------------------------------
    def walls(self):
        out = outline_of(self.rects)
        return [(np.array(out[k], float), np.array(out[(k + 1) % len(out)], float)) for k in range(len(out))]

    def add_room(self, albedos, textures):
        """Floor, ceiling and one object per wall; albedos/textures keyed floor, ceiling, wall0.."""
        H = self.height
        self.add("floor", "floor", {"type": "rect_union", "rects": self.rects, "z": 0.0, "up": True},
                 diffuse(albedos["floor"], textures.get("floor")))
        self.add("ceiling", "ceiling", {"type": "rect_union", "rects": self.rects, "z": H, "up": False},
                 diffuse(albedos["ceiling"], textures.get("ceiling")))
        for k, (p0, p1) in enumerate(self.walls()):
            # u = up, v = along the edge: u x v points to the left of p0 -> p1, into the room
            self.add(f"wall{k}", "wall", {"type": "quad", "origin": [p0[0], p0[1], 0.0], "u": [0, 0, H],
                                          "v": [p1[0] - p0[0], p1[1] - p0[1], 0.0]},
                     diffuse(albedos[f"wall{k}"], textures.get(f"wall{k}")), wall=k)

    # -- placement ---------------------------------------------------------
    def place_floor(self, size, yaw=None, against_wall=False, gap=0.15, tries=300):
        """A free floor footprint {center, size, yaw}: inside the room, `gap` from other floor
        objects; against_wall puts its back (local +y side) at a wall, facing the room."""
        rng = self.rng
        walls = self.walls()
        for _ in range(tries):
            if against_wall:
                k = rng.integers(len(walls))
                p0, p1 = walls[k]
                L = np.linalg.norm(p1 - p0)
                if L < size[0] + 0.4:
                    continue
                d = (p1 - p0) / L
                n = np.array([-d[1], d[0]])                      # into the room
                t = rng.uniform(size[0] / 2 + 0.1, L - size[0] / 2 - 0.1)
                c = p0 + t * d + n * (size[1] / 2 + 0.02)
                yw = math.degrees(math.atan2(-n[1], -n[0])) - 90.0   # local +y points to the wall
                fp = {"center": [c[0], c[1]], "size": list(size), "yaw": yw}
            else:
                lo = np.min(np.array(self.rects)[:, :2], 0)
                hi = np.max(np.array(self.rects)[:, 2:], 0)
                c = rng.uniform(lo, hi)
                yw = rng.uniform(0, 180) if yaw is None else yaw
                fp = {"center": [c[0], c[1]], "size": list(size), "yaw": yw}
            if not in_rects(self.rects, footprint_corners(fp), 0.01 if against_wall else 0.1).all():
                continue
            if any(footprints_overlap(fp, f, gap) for _, f in self.footprints):
                continue
            return fp
        return None

    def add_support(self, oid, center, size, yaw, z):
        self.supports.append({"id": oid, "center": list(center[:2]), "size": list(size), "yaw": yaw, "z": z,
                              "items": []})

    def place_on(self, radius, support=None, tries=100):
        """A free spot (world xy, z, support id) of the given radius on a support surface."""
        rng = self.rng
        cands = [support] if support is not None else list(self.supports)
        rng.shuffle(cands)
        for s in cands:
            for _ in range(tries):
                hx, hy = s["size"][0] / 2 - radius - 0.02, s["size"][1] / 2 - radius - 0.02
                if hx <= 0 or hy <= 0:
                    break
                l = rng.uniform([-hx, -hy], [hx, hy])
                c, sn = math.cos(math.radians(s["yaw"])), math.sin(math.radians(s["yaw"]))
                p = np.array(s["center"]) + np.array([l[0] * c - l[1] * sn, l[0] * sn + l[1] * c])
                if any(np.linalg.norm(p - q) < radius + r + 0.03 for q, r in s["items"]):
                    continue
                s["items"].append((p, radius))
                return p, s["z"], s["id"]
        return None

    def place_on_wall(self, width, height, z0, tries=200, wall=None):
        """(wall index, t, p0, d, n) for a wall rectangle of width x height from z0 up,
        not overlapping other wall items and not behind floor furniture."""
        rng = self.rng
        walls = self.walls()
        for _ in range(tries):
            k = rng.integers(len(walls)) if wall is None else wall
            p0, p1 = walls[k]
            L = np.linalg.norm(p1 - p0)
            if L < width + 0.5:
                continue
            t = rng.uniform(width / 2 + 0.25, L - width / 2 - 0.25)
            if any(k == w and t + width / 2 > a and t - width / 2 < b and z0 + height > c and z0 < e
                   for w, a, b, c, e in self.wall_items):
                continue
            d = (p1 - p0) / L
            n = np.array([-d[1], d[0]])
            return k, t, p0, d, n
        return None


def r3_shape(s):
    return {k: (r3(v) if k not in ("type", "asset") else v) for k, v in s.items()}


# ---------------------------------------------------------------------------
# walk and held-out views
# ---------------------------------------------------------------------------
def free_points(sc, wall_margin, furn_margin, step=0.05):
    lo = np.min(np.array(sc.rects)[:, :2], 0)
    hi = np.max(np.array(sc.rects)[:, 2:], 0)
    X, Y = np.meshgrid(np.arange(lo[0] + step / 2, hi[0], step), np.arange(lo[1] + step / 2, hi[1], step))
    P = np.stack([X.ravel(), Y.ravel()], -1)
    ok = in_rects(sc.rects, P, wall_margin)
    for _, fp in sc.footprints:
        ok &= ~in_footprint(fp, P, furn_margin)
    return P[ok]


def is_free(sc, P, wall_margin, furn_margin):
    ok = in_rects(sc.rects, P, wall_margin)
    for _, fp in sc.footprints:
        ok &= ~in_footprint(fp, P, furn_margin)
    return ok


def interest_points(sc):
    """(object id, centre, weight) of the things the camera should look at."""
    out = []
    for o in sc.objects:
        if o["kind"] in ("wall", "floor", "ceiling", "window", "panel"):
            continue
        V, _ = geom.build_shape(o["shape"])
        c = (V.min(0) + V.max(0)) / 2
        w = 2.0 if o["material"]["model"] in ("principled", "matfusion") else 1.0
        if o["kind"] == "small":
            w = 0.5
        out.append((o["id"], c, w))
    return out


def draw_walk(sc, frames, K, eye=(1.2, 1.8), tries=400):
    """A smooth hand-held walk: a Catmull-Rom path through 4-6 free keyframes at eye height,
    looking at furniture (targets interpolated along the path), with small jitter of
    position (+-2 cm), height (+-4 cm), yaw/pitch (+-1.5 deg) and roll (+-3 deg)."""
    rng = sc.rng
    free = free_points(sc, 0.45, 0.35)
    if len(free) < 10:
        free = free_points(sc, 0.35, 0.25)
    best = None
    for attempt in range(tries):
        nk = int(rng.integers(4, 7)) if attempt < tries // 2 else 3
        pts = free[rng.choice(len(free), nk, replace=False)]
        # greedy nearest-neighbour order from the point farthest from the centroid
        order = [int(np.argmax(np.linalg.norm(pts - pts.mean(0), axis=1)))]
        while len(order) < nk:
            rest = [i for i in range(nk) if i not in order]
            order.append(min(rest, key=lambda i: np.linalg.norm(pts[i] - pts[order[-1]])))
        pts = pts[order]
        dense, _ = catmull_rom(pts, 400)
        if not is_free(sc, dense, 0.3, 0.25).all():
            continue
        length = np.linalg.norm(np.diff(dense, axis=0), axis=1).sum()
        score = -abs(length - 5.0)
        if best is None or score > best[0]:
            best = (score, pts, length)
        if 3.5 <= length <= 7.5:
            break
    if best is None:
        raise RuntimeError("no free walk path in this room")
    _, keys, length = best
    # look targets: slots evenly along the path (at least one per keyframe, up to 7), each the
    # least-looked-at interest object 1-5 m away from the path there; interpolated smoothly
    dense, u = catmull_rom(keys, 2000)
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    ips = interest_points(sc)
    counts = {i: 0.0 for i, _, _ in ips}
    n_slots = int(np.clip(sum(1 for _, _, w in ips if w >= 1.0), len(keys), 7))
    slot_u = np.interp(np.linspace(0, s[-1], n_slots), s, u)
    targets = []
    for us in slot_u:
        p = np.array([np.interp(us, u, dense[:, k]) for k in range(2)])
        cands = [(i, c, w) for i, c, w in ips if 1.0 <= np.linalg.norm(c[:2] - p) <= 5.0] or ips
        i, c, w = min(cands, key=lambda t: (counts[t[0]] / t[2], rng.uniform()))
        counts[i] += 1
        targets.append([c[0], c[1], min(c[2], 1.1)])
    uf = np.interp(np.linspace(0, s[-1], frames), s, u)
    tg_dense, tu = catmull_rom(np.array(targets), 2000)
    # slot j sits at path parameter slot_u[j]: map frame parameters to target-spline parameters
    tf = np.interp(uf, slot_u, np.arange(n_slots))
    tg = np.stack([np.interp(tf, tu, tg_dense[:, k]) for k in range(3)], -1)
    pos = np.stack([np.interp(uf, u, dense[:, k]) for k in range(2)], -1)
    h0 = rng.uniform(*eye)
    z = h0 + smooth_noise(rng, frames, 0.04)
    pos = np.concatenate([pos + np.stack([smooth_noise(rng, frames, 0.02), smooth_noise(rng, frames, 0.02)], -1),
                          z[:, None]], -1)
    yaw_j, pitch_j = smooth_noise(rng, frames, 1.5), smooth_noise(rng, frames, 1.5)
    roll = smooth_noise(rng, frames, 3.0)
    poses = []
    for k in range(frames):
        d = tg[k] - pos[k]
        dist = np.linalg.norm(d)
        yaw = math.atan2(d[1], d[0]) + math.radians(yaw_j[k])
        pitch = math.atan2(d[2], np.linalg.norm(d[:2])) + math.radians(pitch_j[k])
        t = pos[k] + dist * np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw),
                                      math.sin(pitch)])
        poses.append(look_at_pose(pos[k], t, roll[k]))
    return {"frames": frames, "eye_height": r3(h0), "length_m": r3(length), "keyframes": r3(keys),
            "targets": r3(targets), "poses": [r3(C.ravel()) for C in poses]}


# ---------------------------------------------------------------------------
# the walk of generator 2: close-ups of small objects and look-ups at the ceiling
# ---------------------------------------------------------------------------
def facing_normal(sc, o):
    """The horizontal direction (2,) from which a small object can be seen, or None (any):
    a picture frame faces out of its wall, a handle out of its cabinet's front, an object on
    a shelf board out of the shelf's open front."""
    s = o["shape"]
    if o["name"].startswith("frame"):                 # box of local size [w, 0.02, h]: +y into the room
        a = math.radians(s["yaw"])
        return np.array([-math.sin(a), math.cos(a)])
    if o["name"].startswith("handle"):                # on the cabinet's front = local -y
        a = math.radians(s["yaw"])
        return np.array([math.sin(a), -math.cos(a)])
    host = next((x for x in sc.objects if x["id"] == o.get("rests_on")), None)
    if host is not None and host["shape"]["type"] == "shelf":
        a = math.radians(host["shape"]["yaw"])
        return np.array([math.sin(a), -math.cos(a)])
    return None


def close_up_spots(sc, free):
    """{object id: (centre (3,), free floor points 0.45-0.8 m from it on its visible side)}
    for the small objects, so that a walk keyframe can stand close to one."""
    out = {}
    for o in sc.objects:
        if o["kind"] != "small":
            continue
        V, _ = geom.build_shape(o["shape"])
        c = (V.min(0) + V.max(0)) / 2
        d = np.linalg.norm(free - c[:2], axis=1)
        ok = (d >= 0.45) & (d <= 0.8)
        n = facing_normal(sc, o)
        if n is not None:
            ok &= ((free - c[:2]) @ n) >= 0.5 * np.maximum(d, 1e-9)
        if ok.any():
            out[o["id"]] = (c, free[ok])
    return out


def ceiling_points(sc, step=0.25):
    """Sample points (n, 3) of the ceiling (cell centres of a `step` grid over the room)."""
    lo = np.min(np.array(sc.rects)[:, :2], 0)
    hi = np.max(np.array(sc.rects)[:, 2:], 0)
    X, Y = np.meshgrid(np.arange(lo[0] + step / 2, hi[0], step), np.arange(lo[1] + step / 2, hi[1], step))
    P = np.stack([X.ravel(), Y.ravel()], -1)
    P = P[in_rects(sc.rects, P)]
    return np.concatenate([P, np.full((len(P), 1), sc.height - 0.01)], -1)


def yaw_pitch_pose(pos, yaw, pitch, roll_deg):
    t = pos + np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
    return look_at_pose(pos, t, roll_deg)


def draw_walk_v2(sc, frames, eye=(1.2, 1.8), tries=400, close_ups=3):
    """The base of a generator-2 walk: the v1 hand-held walk (Catmull-Rom path through 4-6
    free keyframes, look targets along it, jitter), except that
    - up to `close_ups` keyframes stand 0.45-0.8 m from a small object on its visible side
      (chosen greedily to have the most small objects within 0.7 m, >= 1.0 m apart), with a
      look-target slot on that object there and the camera lowered smoothly (Gaussian over
      +-3 frames, at most 0.9 m) to 0.45 m above it, or to its height when it is on a shelf
      board (hidden by the board above from eye height), not below 0.35 m: small objects
      cover few pixels at 256x192 from farther away;
    - a slot's target prefers, among the least-looked-at objects, the one nearest in
      direction to the previous target (fewer whip-pans); one slot per 0.8 m of path, 7 at most.
    The returned walk holds base poses only; add_look_ups() turns a share of them upwards."""
    rng = sc.rng
    free = free_points(sc, 0.45, 0.35)
    if len(free) < 10:
        free = free_points(sc, 0.35, 0.25)
    spots = close_up_spots(sc, free)
    smalls = {o["id"]: spots[o["id"]][0] if o["id"] in spots else
              (lambda V: (V.min(0) + V.max(0)) / 2)(geom.build_shape(o["shape"])[0])
              for o in sc.objects if o["kind"] == "small"}
    visits, covered = [], set()
    while len(visits) < close_ups:
        cands = []
        for i in sorted(spots):
            if i in visits or any(np.linalg.norm(spots[i][0][:2] - spots[j][0][:2]) < 1.0 for j in visits):
                continue
            near = {j for j, c in smalls.items() if np.linalg.norm(c - spots[i][0]) <= 0.7} - covered
            if near:
                cands.append((len(near), rng.uniform(), i, near))
        if not cands:
            break
        _, _, i, near = max(cands)
        visits.append(i)
        covered |= near
    best = None
    for attempt in range(tries):
        # 100 tries with all the visits, then one fewer each 50 tries; 3 keyframes last
        nv = max(0, len(visits) - max(0, attempt - 50) // 50) if attempt < tries - 50 else 0
        vis = visits[:nv]
        nk = int(rng.integers(4, 7)) if attempt < tries - 50 else 3
        nk = max(nk, len(vis) + 1)
        pts = [spots[i][1][rng.integers(len(spots[i][1]))] for i in vis]
        pts = np.array(pts + list(free[rng.choice(len(free), nk - len(vis), replace=False)]))
        tag = list(vis) + [None] * (nk - len(vis))
        order = [int(np.argmax(np.linalg.norm(pts - pts.mean(0), axis=1)))]
        while len(order) < nk:
            rest = [i for i in range(nk) if i not in order]
            order.append(min(rest, key=lambda i: np.linalg.norm(pts[i] - pts[order[-1]])))
        pts, tag = pts[order], [tag[i] for i in order]
        if min(np.linalg.norm(pts[i + 1] - pts[i]) for i in range(nk - 1)) < 0.3:
            continue
        dense, _ = catmull_rom(pts, 400)
        if not is_free(sc, dense, 0.3, 0.25).all():
            continue
        length = np.linalg.norm(np.diff(dense, axis=0), axis=1).sum()
        score = -abs(length - 5.0) + 3.0 * len(vis) + (1.0 if nk >= 4 else 0.0)
        if best is None or score > best[0]:
            best = (score, pts, tag, length)
        if 3.5 <= length <= 8.0 and nk >= 4 and len(vis) == nv:
            break
    if best is None:
        raise RuntimeError("no free walk path in this room")
    _, keys, tag, length = best
    dense, u = catmull_rom(keys, 2000)
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    ips = interest_points(sc)
    counts = {i: 0.0 for i, _, _ in ips}
    n_slots = int(np.clip(sum(1 for _, _, w in ips if w >= 1.0), len(keys), min(7, max(len(keys), round(length / 0.8)))))
    # close-up slots at their keyframes (u = keyframe index); even slots not within 0.5 m of one
    close = [(float(k), tag[k]) for k in range(len(keys)) if tag[k] is not None]
    s_close = [np.interp(uk, u, s) for uk, _ in close]
    slots = [(float(np.interp(se, s, u)), None) for se in np.linspace(0, s[-1], n_slots)
             if all(abs(se - sc_) >= 0.5 for sc_ in s_close)] + close
    slots.sort(key=lambda t: t[0])
    slot_u = np.array([t[0] for t in slots])
    centre = {i: c for i, c, _ in ips}

    def path_at(us):
        return np.array([np.interp(us, u, dense[:, k]) for k in range(2)])
    # every lamp (the brightest emitters) gets a slot of its own: the free slot whose path
    # point is nearest to 2 m from it (least-looked-at targets alone can leave a lamp unseen)
    free_slots = [j for j, (_, oid) in enumerate(slots) if oid is None]
    for o in sc.objects:
        if o["kind"] == "lamp" and len(free_slots) > 1:
            j = min(free_slots, key=lambda j: abs(np.linalg.norm(centre[o["id"]][:2] - path_at(slots[j][0])) - 2.0))
            slots[j] = (slots[j][0], ("lamp", o["id"]))
            free_slots.remove(j)
    targets = []
    for us, oid in slots:
        if isinstance(oid, tuple):                    # a lamp's slot
            c = centre[oid[1]]
            counts[oid[1]] += 1
            targets.append([c[0], c[1], min(c[2], 1.1)])
            continue
        if oid is not None:
            counts[oid] += 1
            targets.append(list(centre[oid]))
            continue
        p = path_at(us)
        cands = [(i, c, w) for i, c, w in ips if 1.0 <= np.linalg.norm(c[:2] - p) <= 5.0] or ips

        def turn(c):                                  # 0..1: the turn from the previous target
            if not targets:
                return 0.0
            a, b = np.asarray(targets[-1][:2]) - p, c[:2] - p
            return math.acos(np.clip(a @ b / max(1e-9, np.linalg.norm(a) * np.linalg.norm(b)), -1, 1)) / math.pi
        i, c, w = min(cands, key=lambda t: (counts[t[0]] / t[2] + 0.6 * turn(t[1]), rng.uniform()))
        counts[i] += 1
        targets.append([c[0], c[1], min(c[2], 1.1)])
    uf = np.interp(np.linspace(0, s[-1], frames), s, u)
    if len(slots) > 1:
        tg_dense, tu = catmull_rom(np.array(targets), 2000)
        tf = np.interp(uf, slot_u, np.arange(len(slots)))
        tg = np.stack([np.interp(tf, tu, tg_dense[:, k]) for k in range(3)], -1)
    else:
        tg = np.repeat(np.array(targets), frames, 0)
    pos = np.stack([np.interp(uf, u, dense[:, k]) for k in range(2)], -1)
    h0 = rng.uniform(*eye)
    z = h0 + smooth_noise(rng, frames, 0.04)
    kf = np.arange(frames)
    for uk, oid in close:
        kc = int(np.argmin(np.abs(uf - uk)))
        o = next(x for x in sc.objects if x["id"] == oid)
        host = next((x for x in sc.objects if x["id"] == o.get("rests_on")), None)
        on_shelf = host is not None and host["shape"]["type"] == "shelf"
        hc = max(0.35, h0 - 0.9, centre[oid][2] + (0.05 if on_shelf else 0.45))
        if hc < h0:
            z = z + (hc - h0) * np.exp(-0.5 * ((kf - kc) / 3.0) ** 2)
    pos = np.concatenate([pos + np.stack([smooth_noise(rng, frames, 0.02), smooth_noise(rng, frames, 0.02)], -1),
                          z[:, None]], -1)
    yaw_j, pitch_j = smooth_noise(rng, frames, 1.5), smooth_noise(rng, frames, 1.5)
    roll = smooth_noise(rng, frames, 3.0)
    d = tg - pos
    yaw_b = np.arctan2(d[:, 1], d[:, 0])
    pitch_b = np.arctan2(d[:, 2], np.linalg.norm(d[:, :2], axis=1))
    close_frames = []
    for uk, oid in close:
        k = int(np.argmin(np.abs(uf - uk)))
        close_frames.append({"object": oid, "frame": k, "distance_m": r3(np.linalg.norm(centre[oid] - pos[k]))})
    walk = {"frames": frames, "eye_height": r3(h0), "length_m": r3(length), "keyframes": r3(keys),
            "targets": r3(targets), "close_ups": close_frames, "look_ups": [], "poses": None}
    walk["_state"] = {"pos": pos, "yaw_b": yaw_b, "pitch_b": pitch_b, "yaw_j": np.radians(yaw_j),
                      "pitch_j": np.radians(pitch_j), "roll": roll, "w": np.zeros(frames),
                      "yaw_u": np.zeros(frames), "pitch_u": np.zeros(frames)}
    walk["poses"] = [r3(C.ravel()) for C in walk_poses(walk["_state"])]
    return walk


def walk_poses(st, ks=None):
    """Poses of frames ks (all by default): the base look direction blended towards the
    look-up direction by weight w, then the hand-held jitter and roll."""
    ks = range(len(st["pos"])) if ks is None else ks
    out = []
    for k in ks:
        w = st["w"][k]
        dy = (st["yaw_u"][k] - st["yaw_b"][k] + math.pi) % (2 * math.pi) - math.pi
        yaw = st["yaw_b"][k] + w * dy + st["yaw_j"][k]
        pitch = st["pitch_b"][k] + w * (st["pitch_u"][k] - st["pitch_b"][k]) + st["pitch_j"][k]
        out.append(yaw_pitch_pose(st["pos"][k], yaw, pitch, st["roll"][k]))
    return out


LOOK_UP_SHARE = 0.3            # about this share of the frames look up (pitch >= 20 deg)
LOOK_UP_OFFSETS = (30, 50, 70, 90, 110)     # degrees sideways (either side) from the base direction
LOOK_UP_PITCH = (24, 31, 38, 45)            # degrees above the horizon
LOOK_UP_PAN = 40.0                          # degrees of yaw swept over an episode's plateau
LOOK_UP_RAMP = (1 / 3, 2 / 3)               # blend weights of the frames turning up (and, reversed, down)


def add_look_ups(sc, walk, K, forbid=None, want=(), caps=()):
    """Turns a share of a base walk's frames up and sideways: about frames * 0.3 / 4.5
    episodes (3 for 40 frames) spread along the walk, away from the close-up frames; each
    turns up over 2 frames (blend weights 1/3, 2/3 from the base direction), holds 3-4
    frames at pitch 24-45 deg, 30-110 deg to one side of the base direction, panning 40 deg
    over them, and turns back down over 2 frames (jitter and roll stay on). Each episode
    takes, of its candidate directions, the one whose frames' frusta add the most ceiling
    points not yet in any frustum (and points of `want`, (points, weight) pairs: a known
    ceiling panel, a window meant to be partly seen), smaller turns slightly preferred; a
    direction whose frames would see any point of `forbid` (an emitter meant to stay unseen,
    grown by a guard band) is never taken, nor one that would bring the share of the points
    of a cap (points, fraction) inside some frame's frustum above that fraction (or above
    what the other frames already see, + 0.02): a window meant to be partly seen. Sets
    walk['poses'], walk['look_ups'], walk['up_frames'] (pitch >= 20 deg) and
    walk['ceiling_frustum_fraction']; drops the internal state."""
    rng = sc.rng
    st = walk.pop("_state")
    n = len(st["pos"])
    ceil = ceiling_points(sc)
    pts = np.concatenate([ceil] + [p for p, _ in want])
    wts = np.concatenate([np.ones(len(ceil))] + [np.full(len(p), w) for p, w in want])
    n_ep = max(1, int(round(n * LOOK_UP_SHARE / 4.5)))
    busy = np.zeros(n, bool)
    for c in walk["close_ups"]:
        busy[max(0, c["frame"] - 1):c["frame"] + 2] = True
    ramp = list(LOOK_UP_RAMP)
    plan = []
    for j in range(n_ep):
        plateau = min(int(rng.integers(3, 5)), n - 2 * len(ramp))    # short walks: a shorter plateau
        if plateau < 1:
            break                                                       # too few frames for a look-up
        span = plateau + 2 * len(ramp)
        c = int(round((j + 0.5) * n / n_ep + rng.uniform(-2, 2)))
        k0 = int(np.clip(c - span // 2, 0, n - span))
        for shift in (0, 1, -1, 2, -2, 3, -3, 4, -4, 5, -5):
            a = int(np.clip(k0 + shift, 0, n - span))
            if not busy[a:a + span].any() and not any(a < b1 and b0 < a + span for b0, b1 in plan):
                plan.append((a, a + span))
                break
    plan.sort()
    # coverage by the frames that stay as they are
    ep_frames = np.zeros(n, bool)
    for a, b in plan:
        ep_frames[a:b] = True
    base = walk_poses(st, [k for k in range(n) if not ep_frames[k]])
    seen = in_frustum(pts, base, K).any(0) if base else np.zeros(len(pts), bool)
    cap_seen = [in_frustum(cp, base, K).any(0) if base else np.zeros(len(cp), bool) for cp, _ in caps]
    caps = [(cp, max(f, cs.mean() + 0.02)) for (cp, f), cs in zip(caps, cap_seen)]

    def set_episode(a, b, yaw0, pitch, pan):
        plateau = b - a - 2 * len(ramp)
        st["w"][a:b] = ramp + [1.0] * plateau + ramp[::-1]
        t = np.concatenate([np.zeros(len(ramp)), np.linspace(0, 1, plateau), np.ones(len(ramp))])
        st["yaw_u"][a:b] = yaw0 + math.radians(pan) * (t - 0.5)
        st["pitch_u"][a:b] = math.radians(pitch)

    for a, b in plan:
        mid = (a + b - 1) // 2
        best = None
        for off in LOOK_UP_OFFSETS:
            for sgn in (1, -1):
                for p in LOOK_UP_PITCH:
                    for pan in (LOOK_UP_PAN, -LOOK_UP_PAN):
                        set_episode(a, b, st["yaw_b"][mid] + sgn * math.radians(off), p, pan)
                        P = walk_poses(st, range(a, b))
                        if forbid is not None and len(forbid) and in_frustum(forbid, P, K).any():
                            continue
                        capc = [in_frustum(cp, P, K).any(0) | cs for (cp, _), cs in zip(caps, cap_seen)]
                        if any(c.mean() > f for c, (_, f) in zip(capc, caps)):
                            continue
                        cov = in_frustum(pts, P, K).any(0)
                        gain = float((wts * (cov & ~seen)).sum())
                        score = gain * (1.0 + rng.uniform(0, 0.15)) * (1.0 - 0.2 * off / 110.0)
                        if best is None or score > best[0]:
                            best = (score, sgn * off, p, pan, cov, capc)
        if best is None:
            st["w"][a:b] = 0.0
            continue
        _, off, p, pan, cov, capc = best
        set_episode(a, b, st["yaw_b"][mid] + math.radians(off), p, pan)
        cap_seen = capc
        seen |= cov
        walk["look_ups"].append({"frames": [a, b - 1], "yaw_offset_deg": off, "pitch_deg": p, "pan_deg": pan})
    poses = walk_poses(st)
    if forbid is not None and len(forbid) and in_frustum(forbid, poses, K).any():
        raise RuntimeError("a walk frame sees the emitter meant to stay unseen")
    pitch = [math.degrees(math.asin(np.clip(C[2, 2], -1, 1))) for C in poses]   # forward . up
    walk["up_frames"] = int(sum(1 for q in pitch if q >= 20.0))
    walk["ceiling_frustum_fraction"] = r3(in_frustum(ceil, poses, K).any(0).mean())
    walk["poses"] = [r3(C.ravel()) for C in poses]
    return walk


def draw_holdout(sc, walk_poses, n):
    """n held-out views away (>= 0.6 m, relaxed if the room is small) from every walk position,
    at heights 1.0-1.9 m, looking at random furniture >= 1 m away."""
    rng = sc.rng
    W = np.array([np.asarray(C).reshape(4, 4)[:2, 3] for C in walk_poses])
    free = free_points(sc, 0.3, 0.25)
    ips = interest_points(sc)
    for dmin in (0.8, 0.6, 0.45, 0.3, 0.0):
        far = free[np.min(np.linalg.norm(free[:, None, :] - W[None], axis=2), axis=1) >= dmin]
        if len(far) >= n:
            break
    poses = []
    chosen = []
    for _ in range(n):
        for _try in range(200):
            p = far[rng.integers(len(far))]
            if all(np.linalg.norm(p - q) > 0.5 for q in chosen) or _try > 150:
                break
        chosen.append(p)
        cands = [c for _, c, _ in ips if np.linalg.norm(c[:2] - p) >= 1.0] or [c for _, c, _ in ips]
        c = cands[rng.integers(len(cands))]
        eye = np.array([p[0], p[1], rng.uniform(1.0, 1.9)])
        poses.append(look_at_pose(eye, c, rng.uniform(-2, 2)))
    return {"views": n, "poses": [r3(C.ravel()) for C in poses]}


# ---------------------------------------------------------------------------
# emitters placed against the walk
# ---------------------------------------------------------------------------
def panel_points(o):
    V, _ = geom.build_shape(dict(o["shape"], cell=0.1))
    return V


def grown_panel_points(shape, margin):
    """Points of a quad shape grown by `margin` on every side (a guard band around it)."""
    o, u, v = (np.asarray(shape[k], np.float64) for k in ("origin", "u", "v"))
    lu, lv = np.linalg.norm(u), np.linalg.norm(v)
    g = {"type": "quad", "origin": (o - margin * (u / lu + v / lv)).tolist(),
         "u": (u * (lu + 2 * margin) / lu).tolist(), "v": (v * (lv + 2 * margin) / lv).tolist(), "cell": 0.05}
    V, _ = geom.build_shape(g)
    return V


def ceiling_panel(sc, size, walk_poses, K, want, version=1):
    """A ceiling panel (facing down) of size (sx, sy): want='seen' picks a spot inside the
    walk's view (frustum fraction >= 0.15; version 2: >= 0.6 where there is one),
    want='unseen' a spot no walk frame's frustum reaches: version 1 nearest to the walk (a
    panel above the walk's view), version 2 (against the base frames, before the look-ups,
    which then avoid it) with a 0.15 m guard band, about 1.5 m from the walk. Returns
    (score, shape, frustum fraction, distance to the walk) or None."""
    H = sc.height
    lo = np.min(np.array(sc.rects)[:, :2], 0)
    hi = np.max(np.array(sc.rects)[:, 2:], 0)
    W = np.array([np.asarray(C).reshape(4, 4)[:2, 3] for C in walk_poses])
    best = None
    cands = []
    for x in np.arange(lo[0] + 0.25, hi[0] - size[0] - 0.2, 0.25):
        for y in np.arange(lo[1] + 0.25, hi[1] - size[1] - 0.2, 0.25):
            corners = np.array([[x, y], [x + size[0], y], [x, y + size[1]], [x + size[0], y + size[1]]])
            if not in_rects(sc.rects, corners, 0.2).all():
                continue
            if any(o["kind"] == "panel" and abs(o["shape"]["origin"][0] + o["size"][0] / 2 - x - size[0] / 2)
                   < (o["size"][0] + size[0]) / 2 + 0.2 and abs(o["shape"]["origin"][1] + o["size"][1] / 2
                                                               - y - size[1] / 2) < (o["size"][1] + size[1]) / 2 + 0.2
                   for o in sc.objects):
                continue
            shape = {"type": "quad", "origin": [x, y, H - 0.005], "u": [0, size[1], 0], "v": [size[0], 0, 0]}
            P = panel_points({"shape": shape})
            frac = in_frustum(P, walk_poses, K).any(0).mean()
            c = np.array([x + size[0] / 2, y + size[1] / 2])
            dwalk = np.min(np.linalg.norm(W - c, axis=1))
            if version >= 2:
                if want == "unseen":
                    if in_frustum(grown_panel_points(shape, 0.15), walk_poses, K).any():
                        continue
                    cands.append((-abs(dwalk - 1.5) + sc.rng.uniform(0, 0.3), shape, frac, dwalk))
                elif frac >= 0.15:
                    cands.append((-abs(dwalk - 1.0) + sc.rng.uniform(0, 0.5) + (2.0 if frac >= 0.6 else 0.0),
                                  shape, frac, dwalk))
                continue
            if want == "unseen":
                if frac > 0:
                    continue
                score = -dwalk
            else:
                if frac < 0.15:
                    continue
                score = -abs(dwalk - 1.0) + sc.rng.uniform(0, 0.5)
            if best is None or score > best[0]:
                best = (score, shape, frac, dwalk)
    if version >= 2:
        return max(cands, key=lambda t: t[0]) if cands else None
    return best


def window_on_wall(sc, walk_poses, K, want, size, version=1):
    """A window panel 4 mm in front of a wall, emitting into the room. want='partial' picks a
    placement of which only 3-35 % of the area falls inside any walk frame's frustum;
    'seen' at least 40 %."""
    rng = sc.rng
    w, h = size
    cands = []
    for k, (p0, p1) in enumerate(sc.walls()):
        L = np.linalg.norm(p1 - p0)
        if L < w + 0.6:
            continue
        d = (p1 - p0) / L
        n = np.array([-d[1], d[0]])
        for t in np.arange(w / 2 + 0.3, L - w / 2 - 0.3 + 1e-9, 0.25):
            z0 = min(0.9, sc.height - h - 0.2)
            if any(k == wk and t + w / 2 > a and t - w / 2 < b for wk, a, b, _, _ in sc.wall_items):
                continue
            o = np.array([*(p0 + (t - w / 2) * d + 0.004 * n), z0])
            shape = {"type": "quad", "origin": o.tolist(), "u": [0, 0, h], "v": (np.append(d, 0) * w).tolist()}
            P = panel_points({"shape": shape})
            frac = in_frustum(P, walk_poses, K).any(0).mean()
            cands.append((k, t, z0, shape, frac))
    ok = [c for c in cands if (0.03 <= c[4] <= 0.35 if want == "partial" else c[4] >= 0.4)]
    if version >= 2 and want == "partial" and any(c[4] >= 0.1 for c in ok):
        ok = [c for c in ok if c[4] >= 0.1]       # less likely to be hidden altogether by occlusion
    if not ok:
        ok = sorted(cands, key=lambda c: abs(c[4] - (0.15 if want == "partial" else 1.0)))[:3]
    if not ok:
        return None
    k, t, z0, shape, frac = ok[rng.integers(len(ok))]
    sc.wall_items.append((k, t - w / 2, t + w / 2, z0, z0 + h))
    return k, shape, frac


# ---------------------------------------------------------------------------
# seeds
# ---------------------------------------------------------------------------
def draw_seed(seed, render=None, generator=VERSION):
    """A random room from a seed; the feature flags are drawn first, then the room.
    generator=1 draws exactly what version 1 drew (the walk looks at the furniture only)."""
    if generator not in GENERATORS:
        raise ValueError(f"unknown generator version {generator}")
    rng = np.random.default_rng(seed)
    render = dict(DEFAULT_RENDERS[generator], **(render or {}))
    feat = {
        "l_shaped": bool(rng.uniform() < 0.45),
        "matfusion_brdf": bool(rng.uniform() < 0.35),
        "unseen_emitter": bool(rng.uniform() < 0.3),
        "partial_window": bool(rng.uniform() < 0.4),
        "small_objects": bool(rng.uniform() < 0.6),
        "high_ratio": bool(rng.uniform() < 0.25),
        "scanned_mesh": bool(rng.uniform() < 0.6),
    }
    n_emit = int(rng.integers(1, 5))
    if feat["unseen_emitter"]:
        n_emit = max(n_emit, 2)          # the unseen panel plus at least one light the walk sees
    if feat["high_ratio"]:
        n_emit = max(n_emit, 2)
    if feat["l_shaped"]:
        X, Y = snap(rng.uniform(5.0, 8.0)), snap(rng.uniform(5.0, 8.0))
        X2, Y1 = snap(X * rng.uniform(0.45, 0.65)), snap(Y * rng.uniform(0.4, 0.6))
        rects = [[0, 0, X, Y1], [0, Y1, X2, Y]]
    else:
        X, Y = snap(rng.uniform(3.0, 7.0)), snap(rng.uniform(3.0, 6.0))
        rects = [[0, 0, X, Y]]
    H = round(rng.uniform(2.4, 3.1) / 0.05) * 0.05
    sc = Scene(rng, rects, H)
    sc.features = feat
    fov = float(rng.uniform(60, 80))

    # room surfaces: distinct albedos, ~1/4 textured
    n_walls = len(outline_of(rects))
    albedos = {"floor": draw_colour(rng, rng.uniform(0.12, 0.5), rng.uniform(0.1, 0.6)),
               "ceiling": draw_colour(rng, rng.uniform(0.7, 0.85), rng.uniform(0.0, 0.1))}
    for k in range(n_walls):
        albedos[f"wall{k}"] = draw_colour(rng, rng.uniform(0.3, 0.8), rng.uniform(0.05, 0.6))
    textures = {}
    for key in albedos:
        if rng.uniform() < 0.25:
            textures[key] = draw_texture(rng, key.rstrip("0123456789"))
    sc.add_room(albedos, textures)

    # furniture on the floor
    area = sum((r[2] - r[0]) * (r[3] - r[1]) for r in rects)
    n_furn = int(np.clip(round(area / 5.0 + rng.uniform(0, 2)), 3, 8))
    kinds = ["table"]
    pool = ["table", "cabinet", "shelf", "box", "stack", "cylinder", "ball"] + (["mesh"] * 2 if feat["scanned_mesh"] else [])
    while len(kinds) < n_furn:
        kinds.append(str(rng.choice(pool)))
    if feat["scanned_mesh"] and "mesh" not in kinds:
        kinds[-1] = "mesh"
    for kind in kinds:
        add_furniture(sc, kind)

    # small objects and things resting on the furniture
    if feat["small_objects"]:
        for _ in range(int(rng.integers(2, 5))):
            add_small(sc, str(rng.choice(["cup", "frame", "ball_small", "cup"])))
    for _ in range(int(rng.integers(1, 3))):
        add_on_top(sc, str(rng.choice(["sphere", "box", "mesh" if feat["scanned_mesh"] else "cylinder"])))

    # lamps rest on tables: decide the emitter mix now, place the lamp before the walk
    # the emitter mix: the special ones first, then random kinds up to n_emit
    emit = []
    if feat["unseen_emitter"]:
        emit.append("ceiling_unseen")
    if feat["high_ratio"]:
        emit += ["lamp", "window"]           # lamp ~100 vs window ~1
    elif feat["partial_window"]:
        emit.append("window")
    while len(emit) < n_emit:
        emit.append(str(rng.choice(["lamp", "ceiling", "window"])))
    lamps = [e for e in emit if e == "lamp"]
    for _ in lamps:
        r = 100.0 if feat["high_ratio"] else float(rng.uniform(20, 100))
        add_lamp(sc, r * rng.uniform(0.95, 1.0), str(rng.choice(["warm", "neutral"])), float(rng.uniform(0.1, 0.2)))

    assign_glossy(sc, feat["matfusion_brdf"])

    K = intrinsics(render["width"], render["height"], fov)
    if generator == 1:
        walk = draw_walk(sc, render["frames"], None)
        poses = walk["poses"]
    else:
        # the base walk, then the panel meant to stay unseen (against the base frames), then
        # the look-ups (which avoid it), then the other emitters against the final frames
        walk = draw_walk_v2(sc, render["frames"])
        forbid, caps, want = None, [], []
        first = [0] if emit and emit[0] == "ceiling_unseen" else []
        if feat["partial_window"] and "window" in emit:
            first.append(emit.index("window"))
        for j in first:
            o = place_emitter(sc, emit[j], walk["poses"], K, feat, generator)
            if o is not None and o.get("intended") == "unseen":
                forbid = grown_panel_points(o["shape"], 0.1)
            if o is not None and o.get("intended") == "partial":
                caps.append((panel_points(o), 0.35))
                want.append((panel_points(o), 1.0))
        emit = [e for j, e in enumerate(emit) if j not in first]
        walk = add_look_ups(sc, walk, K, forbid=forbid, want=want, caps=caps)
        poses = walk["poses"]
        for o in sc.objects:
            if o.get("intended") in ("unseen", "partial"):
                o["frustum_fraction"] = r3(in_frustum(panel_points(o), poses, K).any(0).mean())

    for e in emit:
        place_emitter(sc, e, poses, K, feat, generator)
    if not any(o["material"]["model"] == "emitter" for o in sc.objects):
        raise RuntimeError("no emitter could be placed")
    hold = draw_holdout(sc, poses, render["holdout_views"])
    return finish(sc, f"s{seed:02d}", seed, None, fov, render, walk, hold, generator)


def place_emitter(sc, e, poses, K, feat, generator):
    """Places one emitter of the drawn mix ('ceiling', 'ceiling_unseen', 'window'; lamps are
    placed before the walk) against the walk's frames; returns the object or None."""
    rng = sc.rng
    if e in ("ceiling", "ceiling_unseen"):
        size = (snap(rng.uniform(0.5, 1.25), 0.05), snap(rng.uniform(0.5, 1.25), 0.05))
        want = "unseen" if e == "ceiling_unseen" else "seen"
        best = ceiling_panel(sc, size, poses, K, want, generator)
        if best is None and want == "unseen":
            size = (0.5, 0.5)
            best = ceiling_panel(sc, size, poses, K, want, generator)
        if best is None:
            size, want = (0.5, 0.5), "seen"
            best = ceiling_panel(sc, size, poses, K, want, generator)
        if best is None:
            e = "window"                  # no ceiling spot the walk sees: a window instead
    if e in ("ceiling", "ceiling_unseen"):
        _, shape, frac, _ = best
        radiance = float(rng.uniform(2, 40))
        if feat["high_ratio"]:
            radiance = float(rng.uniform(5, 15))
        return sc.add(f"ceiling_panel{sum(o['kind'] == 'panel' for o in sc.objects)}", "panel", shape,
                      emitter(radiance, str(rng.choice(["neutral", "warm", "cool"]))), size=list(size),
                      frustum_fraction=r3(frac), intended=("unseen" if want == "unseen" else "seen"))
    if e == "window":
        want = "partial" if feat["partial_window"] and not any(o["kind"] == "window" for o in sc.objects) else "seen"
        size = (snap(rng.uniform(0.8, 1.6), 0.05), snap(rng.uniform(0.8, 1.3), 0.05))
        res = window_on_wall(sc, poses, K, want, size, generator)
        if res is None:
            return None
        k, shape, frac = res
        radiance = 1.0 if feat["high_ratio"] else float(rng.uniform(1, 6))
        return sc.add(f"window{sum(o['kind'] == 'window' for o in sc.objects)}", "window", shape,
                      emitter(radiance, "daylight"), wall=int(k), size=list(size), frustum_fraction=r3(frac),
                      intended=want)
    return None


def add_furniture(sc, kind):
    rng = sc.rng
    wood = lambda: draw_colour(rng, rng.uniform(0.1, 0.45), rng.uniform(0.3, 0.7))  # noqa: E731
    tex = lambda: draw_texture(rng, "furniture") if rng.uniform() < 0.25 else None  # noqa: E731
    if kind == "table":
        size = (snap(rng.uniform(0.8, 1.6), 0.05), snap(rng.uniform(0.6, 0.9), 0.05))
        fp = sc.place_floor(size)
        if fp is None:
            return
        h = round(rng.uniform(0.7, 0.78), 3)
        o = sc.add(f"table{len(sc.objects)}", "furniture",
                   {"type": "table", "center": fp["center"], "size": size, "height": h, "yaw": fp["yaw"]},
                   diffuse(wood(), tex()))
        sc.footprints.append((o["id"], fp))
        sc.add_support(o["id"], fp["center"], size, fp["yaw"], h)
    elif kind == "cabinet":
        size = (snap(rng.uniform(0.6, 1.4), 0.05), snap(rng.uniform(0.4, 0.6), 0.05))
        fp = sc.place_floor(size, against_wall=True)
        if fp is None:
            return
        h = round(rng.uniform(0.6, 1.1), 3)
        o = sc.add(f"cabinet{len(sc.objects)}", "furniture",
                   {"type": "box", "center": [*fp["center"], h / 2], "size": [*size, h], "yaw": fp["yaw"]},
                   diffuse(draw_colour(rng, rng.uniform(0.1, 0.7), rng.uniform(0.0, 0.6)), tex()))
        sc.footprints.append((o["id"], fp))
        sc.add_support(o["id"], fp["center"], size, fp["yaw"], h)
        if sc.features.get("small_objects"):
            # handles: small boxes on the cabinet's front (local -y side)
            R = geom.yaw_matrix(fp["yaw"])
            for j, lx in enumerate((-0.15 * size[0], 0.15 * size[0])):
                p = np.array([*fp["center"], 0.0]) + R @ np.array([lx, -size[1] / 2 - 0.0125, 0.0])
                sc.add(f"handle{len(sc.objects)}", "small",
                       {"type": "box", "center": [p[0], p[1], h * 0.8], "size": [0.02, 0.025, 0.12], "yaw": fp["yaw"]},
                       diffuse(draw_colour(rng, rng.uniform(0.05, 0.8), rng.uniform(0, 0.3))), rests_on=o["id"])
    elif kind == "shelf":
        w, d, h = snap(rng.uniform(0.6, 1.2), 0.05), snap(rng.uniform(0.3, 0.4), 0.05), round(rng.uniform(1.0, 1.9), 2)
        fp = sc.place_floor((w, d), against_wall=True)
        if fp is None:
            return
        boards = int(rng.integers(3, 5))
        o = sc.add(f"shelf{len(sc.objects)}", "furniture",
                   {"type": "shelf", "center": fp["center"], "size": [w, d, h], "boards": boards, "yaw": fp["yaw"]},
                   diffuse(wood(), tex()))
        sc.footprints.append((o["id"], fp))
        for z in geom.shelf_board_tops(fp["center"], (w, d, h), boards)[:-1]:
            # the usable part of a board (inside the sides, in front of the back)
            R = geom.yaw_matrix(fp["yaw"])
            c = np.array(fp["center"]) + (R @ np.array([0, -0.0125, 0]))[:2]
            sc.add_support(o["id"], c, (w - 0.05, d - 0.025), fp["yaw"], z)
    elif kind in ("box", "stack"):
        s = [round(rng.uniform(0.3, 0.8), 2), round(rng.uniform(0.3, 0.8), 2), round(rng.uniform(0.25, 0.7), 2)]
        fp = sc.place_floor(s[:2])
        if fp is None:
            return
        o = sc.add(f"box{len(sc.objects)}", "furniture",
                   {"type": "box", "center": [*fp["center"], s[2] / 2], "size": s, "yaw": fp["yaw"]},
                   diffuse(draw_colour(rng, rng.uniform(0.1, 0.8), rng.uniform(0, 0.8)), tex()))
        sc.footprints.append((o["id"], fp))
        if kind == "stack":
            # a smaller box resting on this one (a box on a box)
            t = [round(s[0] * rng.uniform(0.5, 0.8), 2), round(s[1] * rng.uniform(0.5, 0.8), 2),
                 round(rng.uniform(0.15, 0.4), 2)]
            yaw2 = fp["yaw"] + rng.uniform(-20, 20)
            sc.add(f"box{len(sc.objects)}", "furniture",
                   {"type": "box", "center": [*fp["center"], s[2] + t[2] / 2], "size": t, "yaw": yaw2},
                   diffuse(draw_colour(rng, rng.uniform(0.1, 0.8), rng.uniform(0, 0.8))), rests_on=o["id"])
        else:
            sc.add_support(o["id"], fp["center"], s[:2], fp["yaw"], s[2])
    elif kind == "cylinder":
        r, h = round(rng.uniform(0.15, 0.3), 3), round(rng.uniform(0.4, 1.0), 2)
        fp = sc.place_floor((2 * r, 2 * r), yaw=0.0)
        if fp is None:
            return
        o = sc.add(f"cylinder{len(sc.objects)}", "furniture",
                   {"type": "cylinder", "center": [*fp["center"], 0.0], "radius": r, "height": h, "segments": 48},
                   diffuse(draw_colour(rng, rng.uniform(0.1, 0.8), rng.uniform(0, 0.8)), tex()))
        sc.footprints.append((o["id"], fp))
    elif kind == "ball":
        r = round(rng.uniform(0.15, 0.35), 3)
        fp = sc.place_floor((2 * r, 2 * r), yaw=0.0)
        if fp is None:
            return
        o = sc.add(f"ball{len(sc.objects)}", "furniture",
                   {"type": "sphere", "center": [*fp["center"], r], "radius": r, "subdiv": 4},
                   diffuse(draw_colour(rng, rng.uniform(0.1, 0.8), rng.uniform(0, 0.8))))
        sc.footprints.append((o["id"], fp))
    elif kind == "mesh":
        asset = str(rng.choice(["bunny", "dragon"]))
        h = round(rng.uniform(0.35, 0.7), 2)
        ext = geom.asset_extent(asset, h)
        yaw = float(rng.uniform(0, 360))
        rad = float(np.linalg.norm(ext) / 2)
        fp = sc.place_floor((2 * rad, 2 * rad), yaw=0.0)
        if fp is None:
            return
        o = sc.add(f"{asset}{len(sc.objects)}", "mesh",
                   {"type": "mesh", "asset": asset, "center": [*fp["center"], 0.0], "height": h, "yaw": yaw},
                   diffuse(draw_colour(rng, rng.uniform(0.1, 0.8), rng.uniform(0, 0.8))))
        sc.footprints.append((o["id"], fp))


def put_on(sc, radius, name, kind, shape_at, col):
    """An object of footprint `radius` on a free spot of some support, its shape there
    `shape_at(p, z)` (xy, support height), diffuse of colour `col()`; nothing when no spot
    is free. The random draws come in this order: the spot, the shape, the colour."""
    spot = sc.place_on(radius)
    if spot:
        p, z, sid = spot
        sc.add(f"{name}{len(sc.objects)}", kind, shape_at(p, z), diffuse(col()), rests_on=sid)


def add_on_top(sc, kind):
    rng = sc.rng
    col = lambda: draw_colour(rng, rng.uniform(0.05, 0.85), rng.uniform(0, 0.9))  # noqa: E731
    if kind == "sphere":
        r = round(rng.uniform(0.06, 0.15), 3)
        put_on(sc, r, "sphere", "furniture",
               lambda p, z: {"type": "sphere", "center": [p[0], p[1], z + r], "radius": r, "subdiv": 4}, col)
    elif kind == "box":
        s = [round(rng.uniform(0.1, 0.3), 2), round(rng.uniform(0.1, 0.3), 2), round(rng.uniform(0.08, 0.3), 2)]
        put_on(sc, float(np.hypot(s[0], s[1]) / 2), "box", "furniture",
               lambda p, z: {"type": "box", "center": [p[0], p[1], z + s[2] / 2], "size": s,
                             "yaw": float(rng.uniform(0, 90))}, col)
    elif kind == "cylinder":
        r, h = round(rng.uniform(0.04, 0.1), 3), round(rng.uniform(0.1, 0.3), 2)
        put_on(sc, r, "vase", "furniture",
               lambda p, z: {"type": "cylinder", "center": [p[0], p[1], z], "radius": r, "height": h}, col)
    elif kind == "mesh":
        asset = str(rng.choice(["bunny", "dragon"]))
        h = round(rng.uniform(0.15, 0.3), 2)
        rad = float(np.linalg.norm(geom.asset_extent(asset, h)) / 2)
        put_on(sc, rad, asset, "mesh",
               lambda p, z: {"type": "mesh", "asset": asset, "center": [p[0], p[1], z], "height": h,
                             "yaw": float(rng.uniform(0, 360))}, col)


def add_small(sc, kind):
    """Objects of a few cm: cups on supports, picture frames on walls, small balls."""
    rng = sc.rng
    col = lambda: draw_colour(rng, rng.uniform(0.05, 0.85), rng.uniform(0, 0.9))  # noqa: E731
    if kind == "cup":
        r, h = round(rng.uniform(0.035, 0.045), 4), round(rng.uniform(0.08, 0.1), 3)
        put_on(sc, r, "cup", "small",
               lambda p, z: {"type": "cup", "center": [p[0], p[1], z], "radius": r, "height": h}, col)
    elif kind == "ball_small":
        r = round(rng.uniform(0.025, 0.05), 3)
        put_on(sc, r, "ball_small", "small",
               lambda p, z: {"type": "sphere", "center": [p[0], p[1], z + r], "radius": r, "subdiv": 3}, col)
    elif kind == "frame":
        w, h = round(rng.uniform(0.2, 0.5), 2), round(rng.uniform(0.15, 0.4), 2)
        z0 = round(rng.uniform(1.2, min(1.7, sc.height - h - 0.2)), 2)
        res = sc.place_on_wall(w, h, z0)
        if res is None:
            return
        k, t, p0, d, n = res
        # only where no floor object stands in front of it
        c = p0 + t * d + 0.3 * n
        if not is_free(sc, c[None], 0.0, 0.05).all():
            return
        sc.wall_items.append((k, t - w / 2, t + w / 2, z0, z0 + h))
        cc = p0 + t * d + 0.011 * n
        yaw = math.degrees(math.atan2(d[1], d[0]))
        wall_id = next(o["id"] for o in sc.objects if o.get("wall") == k and o["kind"] == "wall")
        sc.add(f"frame{len(sc.objects)}", "small",
               {"type": "box", "center": [cc[0], cc[1], z0 + h / 2], "size": [w, 0.02, h], "yaw": yaw},
               diffuse(col()), rests_on=wall_id)


def add_lamp(sc, radiance, tint, size):
    """A lamp: an emitting cube resting on a table (or any support)."""
    tables = [s for s in sc.supports if next(o for o in sc.objects if o["id"] == s["id"])["shape"]["type"] == "table"]
    spot = None
    for s in tables + [None]:
        spot = sc.place_on(size * 0.75, s)
        if spot:
            break
    if not spot:
        return None
    p, z, sid = spot
    return sc.add(f"lamp{len(sc.objects)}", "lamp",
                  {"type": "box", "center": [p[0], p[1], z + size / 2 + 0.001], "size": [size] * 3,
                   "yaw": float(sc.rng.uniform(0, 90))}, emitter(radiance, tint), rests_on=sid)


def assign_glossy(sc, use_matfusion):
    """Turns some furniture, meshes and small objects glossy (Mitsuba `principled`, metallic
    0, or matfusion's own BRDF when use_matfusion), with a lobe class each."""
    rng = sc.rng
    cands = [o for o in sc.objects if o["kind"] in ("furniture", "mesh", "small") and o["material"]["model"] == "diffuse"]
    p = {"sphere": 0.8, "mesh": 0.6, "cup": 0.6, "box": 0.4, "cylinder": 0.5, "table": 0.25, "shelf": 0.2}
    chosen = [o for o in cands if rng.uniform() < p.get(o["shape"]["type"], 0.3)]
    if not chosen and cands:
        chosen = [cands[rng.integers(len(cands))]]
    n_mf = 0
    for j, o in enumerate(chosen):
        lobe = str(rng.choice(list(LOBES)))
        (r0, r1), (s0, s1) = LOBES[lobe]
        model = "principled"
        if use_matfusion and (rng.uniform() < 0.45 or (n_mf == 0 and j == len(chosen) - 1)):
            model = "matfusion"
            n_mf += 1
        o["material"] = glossy(model, o["material"]["albedo"], rng.uniform(r0, r1), rng.uniform(s0, s1), lobe)


def finish(sc, name, seed, preset, fov, render, walk, hold, generator=VERSION):
    objs = sc.objects
    emitters = [o for o in objs if o["material"]["model"] == "emitter"]
    rad = [o["material"]["radiance"] for o in emitters]
    glossy_objs = [o for o in objs if o["material"]["model"] in ("principled", "matfusion")]
    summary = {
        "room": "L-shaped" if len(sc.rects) > 1 else "box",
        "emitters": len(emitters),
        "emitter_kinds": sorted({o["kind"] for o in emitters}),
        "emitter_ratio": r3(max(rad) / min(rad)) if rad else None,
        "textured_objects": [o["id"] for o in objs if o["material"].get("texture")],
        "glossy_principled": [o["id"] for o in glossy_objs if o["material"]["model"] == "principled"],
        "glossy_matfusion": [o["id"] for o in glossy_objs if o["material"]["model"] == "matfusion"],
        "lobes": sorted({o["material"]["lobe"] for o in glossy_objs if o["material"].get("lobe")}),
        "small_objects": [o["id"] for o in objs if o["kind"] == "small"],
        "scanned_meshes": sorted({o["shape"]["asset"] for o in objs if o["shape"]["type"] == "mesh"}),
        "unseen_emitter_intended": [o["id"] for o in objs if o.get("intended") == "unseen"],
        "partial_window_intended": [o["id"] for o in objs if o.get("intended") == "partial"],
    }
    for s in sc.supports:
        s.pop("items", None)
    return {
        "version": generator, "generator": GENERATORS[generator], "name": name, "seed": seed, "preset": preset,
        "flags": sc.features, "summary": summary,
        "camera": {"width": render["width"], "height": render["height"], "fov_x_deg": r3(fov)},
        "render": render,
        "room": {"rects": sc.rects, "height": r3(sc.height), "outline": outline_of(sc.rects)},
        "objects": objs, "walk": walk, "holdout": hold,
    }


# ---------------------------------------------------------------------------
# presets
# ---------------------------------------------------------------------------
def reported_room(render, version):
    """The room a user reported: 4.5 x 3.5 x 2.7 m box, Lambertian room surfaces; a table
    (albedo 0.35 0.22 0.12) with a 0.15 m lamp cube (radiance 60) on it; a glossy sphere
    (principled, roughness 0.2, specular 0.5), a glossy box and a glossy bunny (principled,
    other roughness/specular), a matte box; ceiling panel (6), window (3.6), lamp (60).
    Returns the scene (its fixed seed's rng), the fov and the render settings."""
    rng = np.random.default_rng(20240)
    render = dict(DEFAULT_RENDERS[version], **(render or {}))
    sc = Scene(rng, [[0, 0, 4.5, 3.5]], 2.7)
    sc.features = {"l_shaped": False, "matfusion_brdf": False, "unseen_emitter": False, "partial_window": False,
                   "small_objects": False, "high_ratio": False, "scanned_mesh": True}
    sc.add_room({"floor": [0.32, 0.27, 0.22], "ceiling": [0.82, 0.82, 0.8], "wall0": [0.62, 0.6, 0.55],
                 "wall1": [0.55, 0.62, 0.68], "wall2": [0.7, 0.64, 0.52], "wall3": [0.5, 0.58, 0.5]}, {})
    fov = 70.0
    # table in the middle of the +x half, lamp cube on it
    t = sc.add("table", "furniture", {"type": "table", "center": [3.0, 1.2], "size": [1.2, 0.7], "height": 0.75,
                                      "yaw": 0.0}, diffuse([0.35, 0.22, 0.12]))
    sc.footprints.append((t["id"], {"center": [3.0, 1.2], "size": [1.2, 0.7], "yaw": 0.0}))
    sc.add("lamp", "lamp", {"type": "box", "center": [3.4, 1.3, 0.75 + 0.075 + 0.001], "size": [0.15] * 3,
                            "yaw": 20.0}, emitter(60.0, "warm"), rests_on=t["id"])
    sc.add("glossy_sphere", "furniture", {"type": "sphere", "center": [2.7, 1.1, 0.75 + 0.12], "radius": 0.12,
                                          "subdiv": 4},
           glossy("principled", [0.15, 0.25, 0.6], 0.2, 0.5, "weak_sharp"), rests_on=t["id"])
    gb = {"center": [1.2, 2.6], "size": [0.5, 0.5], "yaw": 25.0}
    b = sc.add("glossy_box", "furniture", {"type": "box", "center": [1.2, 2.6, 0.25], "size": [0.5, 0.5, 0.5],
                                           "yaw": 25.0}, glossy("principled", [0.55, 0.12, 0.1], 0.35, 0.9, "medium"))
    sc.footprints.append((b["id"], gb))
    sc.add("glossy_bunny", "mesh", {"type": "mesh", "asset": "bunny", "center": [1.2, 2.6, 0.5], "height": 0.3,
                                    "yaw": 200.0},
           glossy("principled", [0.7, 0.68, 0.6], 0.5, 0.8, "strong_broad"), rests_on=b["id"])
    mb = {"center": [3.6, 2.9], "size": [0.6, 0.4], "yaw": -10.0}
    m = sc.add("matte_box", "furniture", {"type": "box", "center": [3.6, 2.9, 0.225], "size": [0.6, 0.4, 0.45],
                                          "yaw": -10.0}, diffuse([0.3, 0.45, 0.25]))
    sc.footprints.append((m["id"], mb))
    sc.add("ceiling_panel", "panel", {"type": "quad", "origin": [1.85, 1.35, 2.7 - 0.005], "u": [0, 0.8, 0],
                                      "v": [0.8, 0, 0]}, emitter(6.0, "neutral"), size=[0.8, 0.8])
    # window in the west wall (x = 0, wall3 runs from (0,3.5) to (0,0)), 4 mm in front of it
    sc.add("window", "window", {"type": "quad", "origin": [0.004, 2.4, 0.9], "u": [0, 0, 1.2], "v": [0, -1.4, 0]},
           emitter(3.6, "daylight"), wall=3, size=[1.4, 1.2])
    return sc, fov, render


def preset_reported(render=None):
    """z00_reported: the reported room with the generator-1 walk (it looks at the furniture
    only: no frame sees the ceiling or its panel). Kept as it was drawn."""
    sc, fov, render = reported_room(render, 1)
    walk = draw_walk(sc, render["frames"], None, eye=(1.5, 1.6))
    hold = draw_holdout(sc, walk["poses"], render["holdout_views"])
    return finish(sc, "z00_reported", 0, "reported", fov, render, walk, hold, 1)


def preset_reported_up(render=None):
    """z13_reported_up: the reported room with the generator-2 walk: look-ups that see the
    ceiling and its panel (the panel's points count 3 times in the choice of directions)."""
    sc, fov, render = reported_room(render, 2)
    K = intrinsics(render["width"], render["height"], fov)
    walk = draw_walk_v2(sc, render["frames"], eye=(1.5, 1.6))
    panel = next(o for o in sc.objects if o["kind"] == "panel")
    walk = add_look_ups(sc, walk, K, want=[(panel_points(panel), 3.0)])
    hold = draw_holdout(sc, walk["poses"], render["holdout_views"])
    return finish(sc, "z13_reported_up", 0, "reported_up", fov, render, walk, hold, 2)


PRESETS = {"reported": preset_reported, "reported_up": preset_reported_up}
