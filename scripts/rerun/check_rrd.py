#!/usr/bin/env python3
"""Reads a matfusion live-view recording (`replay --rerun FILE.rrd`) back with the Rerun
SDK and checks its entities against the run's own outputs.

usage: check_rrd.py RECORDING.rrd --run DIR [--image-every N]

DIR is the replay's output folder (metrics.json, materials.json, albedo.ply). Checked:
  * world/camera: one pose per integrated frame (metrics.json frames.used), on the
    `frame` timeline, the last one the camera of materials.json's view;
  * world/camera_path, latency/frame_ms, frames/observations: one row per frame;
  * world/camera/image: the pinhole once, an image every N-th frame;
  * world/albedo, world/coverage: the mesh once (static, albedo.ply's vertex and face
    counts), then one colour update per published snapshot (metrics.json snapshots), with
    one colour per vertex; the last coverage colours red exactly where albedo.ply's
    confidence is 0 (emitters aside);
  * coverage/unobserved, coverage/uncertain: one value per snapshot, in [0, 1];
  * objects/<name>/roughness and /specular for every object with a lobe in
    materials.json, their last value the published one.
Prints the entity table; exit code 0 = pass, 1 = fail.
"""
import argparse
import json
import os
import struct
import sys
from collections import defaultdict

import numpy as np
import rerun as rr  # noqa: F401  (loads the bindings)
from rerun.experimental import RrdReader


def read_ply_vertices(path):
    """(vertex count, face count, {property: np.array}) of a binary little-endian PLY."""
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    head = data[:end].decode().splitlines()
    props, nv, nf, elem = [], 0, 0, None
    for line in head:
        w = line.split()
        if w[:1] == ["element"]:
            elem = w[1]
            if elem == "vertex":
                nv = int(w[2])
            elif elem == "face":
                nf = int(w[2])
        elif w[:1] == ["property"] and elem == "vertex":
            props.append((w[2], w[1]))
    fmt = {"float": "f", "uchar": "B", "int": "i", "double": "d"}
    rec = "<" + "".join(fmt[t] for _, t in props)
    size = struct.calcsize(rec)
    rows = [struct.unpack_from(rec, data, end + i * size) for i in range(nv)]
    cols = {name: np.array([r[k] for r in rows]) for k, (name, _) in enumerate(props)}
    return nv, nf, cols


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording")
    ap.add_argument("--run", required=True)
    ap.add_argument("--image-every", type=int, default=5)
    a = ap.parse_args()

    metrics = json.load(open(os.path.join(a.run, "metrics.json")))
    materials = json.load(open(os.path.join(a.run, "materials.json")))
    nv, nf, ply = read_ply_vertices(os.path.join(a.run, "albedo.ply"))
    used, snapshots = metrics["frames"]["used"], metrics["snapshots"]

    # Rows per (entity, component), static and temporal; the last value of each.
    rows = defaultdict(int)
    static = defaultdict(int)
    last = {}
    frames = defaultdict(list)
    for chunk in RrdReader(a.recording).stream():
        batch = chunk.to_record_batch()
        ent = chunk.entity_path
        for name in batch.schema.names:
            if ":" not in name:
                continue
            col = batch.column(name)
            n = sum(1 for v in col.to_pylist() if v is not None)
            if chunk.is_static:
                static[(ent, name)] += n
            else:
                rows[(ent, name)] += n
            vals = [v for v in col.to_pylist() if v is not None]
            if vals:
                last[(ent, name)] = vals[-1]
        if not chunk.is_static and "frame" in batch.schema.names:
            frames[ent].extend(batch.column("frame").to_pylist())

    fails = []

    def check(ok, what):
        print(("  ok   " if ok else "  FAIL ") + what)
        if not ok:
            fails.append(what)

    def count(ent, comp):
        return rows.get((ent, comp), 0)

    def find(ent, suffix):
        keys = [k for k in list(rows) + list(static) if k[0] == ent and k[1].endswith(suffix)]
        return keys[0][1] if keys else None

    print(f"recording {a.recording}: {len(set(k[0] for k in list(rows) + list(static)))} entities")
    for (ent, comp) in sorted(set(list(rows) + list(static))):
        print(f"  {ent:40s} {comp:45s} rows {rows.get((ent, comp), 0):5d} static {static.get((ent, comp), 0)}")

    # Camera.
    tcol = find("/world/camera", "translation")
    check(tcol is not None and count("/world/camera", tcol) == used,
          f"/world/camera: {count('/world/camera', tcol) if tcol else 0} poses for {used} frames")
    view = materials.get("view")
    if tcol and view:
        t = np.array(last[("/world/camera", tcol)], dtype=float).reshape(-1)
        m = np.array(view["camera_to_world"], dtype=float).reshape(4, 4)
        check(np.abs(t - m[:3, 3]).max() < 1e-4, f"last camera position {t} = the published view's {m[:3, 3]}")
    check(sorted(frames["/world/camera"]) == sorted(set(frames["/world/camera"])), "one pose per frame index")
    for ent in ["/world/camera_path", "/latency/frame_ms", "/frames/observations"]:
        c = find(ent, "strips") or find(ent, "scalars")
        check(c is not None and count(ent, c) == used, f"{ent}: {count(ent, c) if c else 0} rows for {used} frames")
    lat = find("/latency/frame_ms", "scalars")
    if lat:
        v = last[("/latency/frame_ms", lat)]
        v = v[0] if isinstance(v, list) else v
        check(0.0 < float(v) < 60e3, f"last latency {float(v):.1f} ms")
    img = find("/world/camera/image", "buffer")
    want_images = (used + a.image_every - 1) // a.image_every if a.image_every > 0 else 0
    check(img is not None and count("/world/camera/image", img) == want_images,
          f"/world/camera/image: {count('/world/camera/image', img) if img else 0} images, want {want_images}")
    pin = find("/world/camera/image", "image_from_camera")
    check(pin is not None, "pinhole logged")

    # Meshes.
    for ent in ["/world/albedo", "/world/coverage"]:
        pos = find(ent, "vertex_positions")
        idx = find(ent, "triangle_indices")
        col = find(ent, "vertex_colors")
        npos = len(last[(ent, pos)]) if pos else 0
        nidx = len(last[(ent, idx)]) if idx else 0
        check(pos is not None and static.get((ent, pos), 0) == 1 and npos == nv,
              f"{ent}: static mesh of {npos} vertices (albedo.ply: {nv})")
        check(nidx == nf, f"{ent}: {nidx} triangles (albedo.ply: {nf})")
        check(col is not None and count(ent, col) == snapshots,
              f"{ent}: {count(ent, col) if col else 0} colour updates for {snapshots} snapshots")
        if col:
            check(len(last[(ent, col)]) == nv, f"{ent}: one colour per vertex")
    col = find("/world/coverage", "vertex_colors")
    if col:
        rgba = np.array(last[("/world/coverage", col)], dtype=np.uint64)
        r, g = (rgba >> 24) & 255, (rgba >> 16) & 255
        red = (r == 230) & (g == 40)
        white = (r == 255) & (g == 255)
        conf = ply["confidence"]
        zero = (conf <= 0.0) & ~white
        check(bool(np.all(red == zero)),
              f"coverage red at {int(red.sum())} vertices = albedo.ply confidence 0 at {int(zero.sum())} (emitters aside)")
    for ent in ["/coverage/unobserved", "/coverage/uncertain"]:
        c = find(ent, "scalars")
        check(c is not None and count(ent, c) == snapshots, f"{ent}: {count(ent, c) if c else 0} values for {snapshots} snapshots")
        if c:
            v = last[(ent, c)]
            v = float(v[0] if isinstance(v, list) else v)
            check(0.0 <= v <= 1.0, f"{ent}: last value {v:.3f}")

    # Objects.
    glossy = [o for o in materials["objects"] if not o["emitter"] and not o.get("diffuse_only", False)]
    check(len(glossy) > 0, f"{len(glossy)} objects with a lobe")
    for o in glossy:
        name = o.get("name") or f"object_{o['id']}"
        for what in ["roughness", "specular"]:
            ent = f"/objects/{name}/{what}"
            c = find(ent, "scalars")
            check(c is not None and count(ent, c) >= 1, f"{ent}: {count(ent, c) if c else 0} values")
            if c:
                v = last[(ent, c)]
                v = float(v[0] if isinstance(v, list) else v)
                check(abs(v - o[what]) < 1e-5, f"{ent}: last {v:.4f} = published {o[what]:.4f}")
            check(find(ent + "/lo", "scalars") is not None and find(ent + "/hi", "scalars") is not None,
                  f"{ent}: uncertainty band")

    print(f"check_rrd: {len(fails)} failed" + ("" if fails else ", PASS"))
    sys.exit(1 if fails else 0)


if __name__ == "__main__":
    main()
