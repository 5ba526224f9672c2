#!/usr/bin/env python3
"""Writes a copy of a sequence (the HDR layout: mesh.ply, traj.txt, cam_params.json, results/,
optionally holdout/) whose world is turned by a quarter turn about x, so that the capture's
+z up becomes +y (`--up +y`) or -y (`--up -y`): the mesh's vertex positions and the
camera-to-world poses are rotated, the frames are the same (linked, not copied). For checking
that exports find the up axis of worlds that are not z-up.

Usage: python3 scripts/gltf/reorient.py SEQ --up +y --out OUT
"""
import argparse
import os
import shutil
import struct
import sys

SIZES = {"char": 1, "uchar": 1, "short": 2, "ushort": 2, "int": 4, "uint": 4, "float": 4, "double": 8,
         "int8": 1, "uint8": 1, "int16": 2, "uint16": 2, "int32": 4, "uint32": 4, "float32": 4, "float64": 8}

# Rotations (row-major 3x3) taking +z to the requested up axis.
ROTATIONS = {
    "+y": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),  # x: x, y: z, z: -y  (+z -> +y)
    "-y": ((1, 0, 0), (0, 0, -1), (0, 1, 0)),  # +z -> -y
    "+z": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
}


def rotate(r, v):
    return tuple(sum(r[i][k] * v[k] for k in range(3)) for i in range(3))


def reorient_ply(src, dst, r):
    data = open(src, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("latin1").splitlines()
    if "format binary_little_endian 1.0" not in header:
        sys.exit(f"{src}: only binary little-endian PLY is supported")
    vertices, props, element = 0, [], None
    for line in header:
        w = line.split()
        if w and w[0] == "element":
            element = w[1]
            if element == "vertex":
                vertices = int(w[2])
        elif w and w[0] == "property" and element == "vertex":
            if w[1] == "list":
                sys.exit(f"{src}: list property in the vertex element")
            props.append((w[2], w[1]))
    stride = sum(SIZES[t] for _, t in props)
    offsets, o = {}, 0
    for name, t in props:
        offsets[name] = (o, t)
        o += SIZES[t]
    for n in "xyz":
        if offsets.get(n, (0, ""))[1] != "float":
            sys.exit(f"{src}: vertex {n} is not a float property")
    body = bytearray(data[end:])
    for i in range(vertices):
        base = i * stride
        p = [struct.unpack_from("<f", body, base + offsets[n][0])[0] for n in "xyz"]
        q = rotate(r, p)
        for n, value in zip("xyz", q):
            struct.pack_into("<f", body, base + offsets[n][0], value)
    with open(dst, "wb") as f:
        f.write(data[:end])
        f.write(body)


def reorient_traj(src, dst, r):
    out = []
    for line in open(src):
        v = [float(x) for x in line.split()]
        if len(v) != 16:
            if line.strip():
                sys.exit(f"{src}: a pose line without 16 numbers")
            continue
        m = [v[0:4], v[4:8], v[8:12]]
        rot = [[sum(r[i][k] * m[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
        t = rotate(r, (m[0][3], m[1][3], m[2][3]))
        rows = [rot[i] + [t[i]] for i in range(3)] + [[0.0, 0.0, 0.0, 1.0]]
        out.append(" ".join(f"{x:.9e}" for row in rows for x in row))
    open(dst, "w").write("\n".join(out) + "\n")


def reorient_seq(seq, out, r):
    os.makedirs(out, exist_ok=True)
    for name in os.listdir(seq):
        s, d = os.path.join(seq, name), os.path.join(out, name)
        if name == "mesh.ply":
            reorient_ply(s, d, r)
        elif name == "traj.txt":
            reorient_traj(s, d, r)
        elif name == "results":
            if not os.path.exists(d):
                os.symlink(os.path.abspath(s), d)
        elif name == "holdout" and os.path.isdir(s):
            reorient_seq(s, d, r)
        elif name == "cam_params.json":
            shutil.copy(s, d)
        # Anything else (scene descriptions, truth) holds world coordinates or is not
        # needed by a replay: left out.


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("seq")
    ap.add_argument("--up", required=True, choices=sorted(ROTATIONS))
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    reorient_seq(a.seq, a.out, ROTATIONS[a.up])
    print(f"{a.seq} -> {a.out}: +z turned to {a.up}")


if __name__ == "__main__":
    main()
