#!/usr/bin/env python3
"""Development stand-in for `matfusion export-scene SCENE --out DIR`.

Writes DIR/scene.json and DIR/objects/obj_{id}.ply following the export
format that matfusion documents (binary little-endian PLY, CCW = front,
world coordinates; cameras camera-to-world with OpenCV axes). Used only
while the real binary lacks the command (cross_check.py --stand-in) and for
the perturbation self-test; the real check always uses matfusion's export.
Supports the shape types quad, box and sphere (icosphere).
"""
import argparse
import json
import math
import os
import struct
import sys

import numpy as np


def quad(origin, u, v):
    o, u, v = (np.asarray(a, float) for a in (origin, u, v))
    verts = np.array([o, o + u, o + u + v, o + v])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    return verts, faces


def merge(parts):
    verts, faces, off = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + off)
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def box(lo, hi, inward):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    d = hi - lo
    ex, ey, ez = np.array([d[0], 0, 0]), np.array([0, d[1], 0]), np.array([0, 0, d[2]])
    # (origin, u, v) with u x v pointing outward
    faces = [
        (lo, ey, ex),            # z = lo, normal -z
        (lo + ez, ex, ey),       # z = hi, normal +z
        (lo, ex, ez),            # y = lo, normal -y
        (lo + ey, ez, ex),       # y = hi, normal +y
        (lo, ez, ey),            # x = lo, normal -x
        (lo + ex, ey, ez),       # x = hi, normal +x
    ]
    parts = [quad(o, v, u) if inward else quad(o, u, v) for o, u, v in faces]
    return merge(parts)


def icosphere(center, radius, subdivisions):
    t = (1 + 5 ** 0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
         (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9),
             (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2),
             (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
             (8, 6, 7), (9, 8, 1)]
    for _ in range(subdivisions):
        cache, new = {}, []

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    V = np.array(verts) * radius + np.asarray(center, float)
    F = np.array(faces)
    # make winding outward (CCW seen from outside)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    out = ((V[F].mean(1) - np.asarray(center, float)) * n).sum(1)
    F[out < 0] = F[out < 0][:, [0, 2, 1]]
    return V, F


def write_ply(path, V, F):
    with open(path, "wb") as f:
        f.write((f"ply\nformat binary_little_endian 1.0\nelement vertex {len(V)}\n"
                 "property float x\nproperty float y\nproperty float z\n"
                 f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n").encode())
        f.write(np.asarray(V, "<f4").tobytes())
        for tri in F:
            f.write(struct.pack("<Biii", 3, *map(int, tri)))


def look_at_c2w(eye, target, up):
    eye, target, up = (np.asarray(a, float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, eye
    return m


def export(scene_path, out):
    scene = json.load(open(scene_path))
    os.makedirs(os.path.join(out, "objects"), exist_ok=True)
    objs = []
    for o in scene["objects"]:
        s = o["shape"]
        if s["type"] == "quad":
            V, F = quad(s["origin"], s["edge_u"], s["edge_v"])
        elif s["type"] == "box":
            V, F = box(s["min"], s["max"], s.get("inward", False))
        elif s["type"] == "sphere":
            V, F = icosphere(s["center"], s["radius"], s.get("subdivisions", 3))
        else:
            sys.exit(f"fake_export: unsupported shape {s['type']}")
        rel = f"objects/obj_{o['id']}.ply"
        write_ply(os.path.join(out, rel), V, F)
        em = o.get("emission")
        objs.append({"id": o["id"], "name": o.get("name", ""), "ply": rel,
                     "albedo": o.get("albedo", [0, 0, 0] if em else [0.5, 0.5, 0.5]),
                     "roughness": o.get("roughness", 1.0), "specular": o.get("specular", 0.0),
                     "emission": em})
    cam = scene["camera"]
    W, H = cam["width"], cam["height"]
    if "fx" in cam:
        fx, fy, cx, cy = cam["fx"], cam["fy"], cam["cx"], cam["cy"]
    else:
        fx = W / (2 * math.tan(math.radians(cam["fov_x_deg"]) / 2))
        fy, cx, cy = fx, (W - 1) / 2, (H - 1) / 2
    up = scene["trajectory"].get("up", [0, 0, 1])
    cams = []
    for kind in ("trajectory", "holdout"):
        for k, kf in enumerate(scene.get(kind, {}).get("keyframes", [])):
            c2w = look_at_c2w(kf["eye"], kf["target"], up)
            cams.append({"name": f"{'traj' if kind == 'trajectory' else 'hold'}_{k:06d}",
                         "c2w": c2w.reshape(-1).tolist(), "width": W, "height": H,
                         "fx": fx, "fy": fy, "cx": cx, "cy": cy})
    json.dump({"name": scene.get("name", ""), "max_depth": scene["render"]["max_depth"],
               "objects": objs, "cameras": cams},
              open(os.path.join(out, "scene.json"), "w"), indent=1)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    export(a.scene, a.out)
