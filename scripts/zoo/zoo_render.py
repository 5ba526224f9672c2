"""Rendering a zoo scene description with Mitsuba 3 and writing matfusion's HDR sequence
layout plus the truth (see README.md in this folder).

Call setup() once before anything else here: it selects the Mitsuba variant recorded by
scripts/mitsuba/install.sh (mf_env) and registers matfusion's BRDF plugin (mf_bsdf).
"""
import json
import math
import os
import shutil
import struct
import sys
import tempfile
import time
import zlib

import numpy as np

import zoo_draw as draw
import zoo_geom as geom

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "mitsuba"))

mi = dr = None
NEAR_CLIP = 0.01
SPP_PASS = 256          # samples per mi.render call (bounded memory); passes are averaged


def setup():
    global mi, dr
    if mi is not None:
        return mi.variant()
    from mf_env import setup_variant
    variant = setup_variant()
    import drjit
    import mitsuba
    mi, dr = mitsuba, drjit
    if variant.startswith("llvm") or variant.startswith("cuda"):
        import mf_bsdf
        mf_bsdf.register()
    return variant


# ---------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------
def write_png16(path, img):
    """16-bit greyscale PNG (big-endian samples, 'Up' filter on every row, zlib level 9)."""
    img = np.asarray(img, np.uint16)
    h, w = img.shape
    raw = img.astype(">u2").view(np.uint8).reshape(h, 2 * w)
    up = raw.copy()
    up[1:] = raw[1:] - raw[:-1]                    # modulo 256 in uint8
    data = np.concatenate([np.full((h, 1), 2, np.uint8), up], 1).tobytes()

    def chunk(tag, body):
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n")
        f.write(chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, 0, 0, 0, 0)))
        f.write(chunk(b"IDAT", zlib.compress(data, 9)))
        f.write(chunk(b"IEND", b""))


def read_png16(path):
    """Reads the PNGs write_png16 writes (16-bit grey, filters None/Sub/Up only)."""
    with open(path, "rb") as f:
        data = f.read()
    pos, idat, w, h = 8, b"", 0, 0
    while pos < len(data):
        n = struct.unpack(">I", data[pos:pos + 4])[0]
        tag, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if tag == b"IHDR":
            w, h = struct.unpack(">II", body[:8])
        elif tag == b"IDAT":
            idat += body
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 2 * w + 1)
    out = np.zeros((h, 2 * w), np.uint8)
    for y in range(h):
        ft, row = raw[y, 0], raw[y, 1:].copy()
        if ft == 1:
            for x in range(2, 2 * w):
                row[x] = row[x] + row[x - 2]
        elif ft == 2 and y > 0:
            row = row + out[y - 1]
        elif ft not in (0, 2):
            raise ValueError("unsupported PNG filter")
        out[y] = row
    return out.view(">u2").reshape(h, w).astype(np.uint16)


def write_exr(path, rgb):
    """Half-float RGB OpenEXR, PIZ-compressed (Mitsuba's default for EXR, lossless)."""
    bmp = mi.Bitmap(np.ascontiguousarray(rgb, dtype=np.float32), pixel_format=mi.Bitmap.PixelFormat.RGB)
    bmp.convert(component_format=mi.Struct.Type.Float16).write(path)


def write_json(path, obj):
    with open(path, "w") as f:
        json.dump(obj, f, indent=1)
        f.write("\n")


def write_sequence_meta(dirpath, K, poses, scale):
    os.makedirs(os.path.join(dirpath, "results"), exist_ok=True)
    cam = {"w": K["w"], "h": K["h"], "fx": round(K["fx"], 6), "fy": round(K["fy"], 6), "cx": K["cx"], "cy": K["cy"],
           "scale": scale}
    write_json(os.path.join(dirpath, "cam_params.json"), {"camera": cam, "fps": 30.0})
    with open(os.path.join(dirpath, "traj.txt"), "w") as f:
        for C in poses:
            f.write(" ".join(f"{x:.9e}" for x in np.asarray(C, np.float64).ravel()) + "\n")


# ---------------------------------------------------------------------------
# geometry of a description
# ---------------------------------------------------------------------------
def build_objects(desc):
    """[(object, V float32, F int32, per-vertex albedo float32)] in id order."""
    out = []
    for o in desc["objects"]:
        V, F = geom.build_shape(o["shape"])
        V = V.astype(np.float32)
        A = geom.vertex_albedo(o["material"], V.astype(np.float64)).astype(np.float32)
        out.append((o, V, F.astype(np.int32), A))
    return out


def write_meshes(objs, out):
    """mesh.ply (what the estimator gets) and truth/albedo.ply (same vertices and faces)."""
    V = np.concatenate([v for _, v, _, _ in objs])
    offs = np.cumsum([0] + [len(v) for _, v, _, _ in objs])[:-1]
    F = np.concatenate([f + k for (_, _, f, _), k in zip(objs, offs)])
    ids = np.concatenate([np.full(len(f), o["id"], np.int32) for o, _, f, _ in objs])
    A = np.concatenate([a for _, _, _, a in objs])
    FA = A[F].mean(axis=1)                     # mean of the linear interpolation over the face
    geom.write_ply_mesh(os.path.join(out, "mesh.ply"), V, F, ids)
    os.makedirs(os.path.join(out, "truth"), exist_ok=True)
    geom.write_ply_mesh(os.path.join(out, "truth", "albedo.ply"), V, F, ids,
                        vertex_props=[("albedo_r", A[:, 0]), ("albedo_g", A[:, 1]), ("albedo_b", A[:, 2])],
                        face_props=[("albedo_r", FA[:, 0]), ("albedo_g", FA[:, 1]), ("albedo_b", FA[:, 2])])


# ---------------------------------------------------------------------------
# Mitsuba scene
# ---------------------------------------------------------------------------
def bsdf_dict(mat, textured_ok, diffuse_only=False):
    model = mat["model"]
    if model == "emitter":
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0, 0.0, 0.0]}}
    if model == "diffuse" or diffuse_only:
        if mat.get("texture") and textured_ok:
            refl = {"type": "mesh_attribute", "name": "vertex_color"}
        else:
            refl = {"type": "rgb", "value": mat["albedo"]}
        inner = {"type": "diffuse", "reflectance": refl}
    elif model == "principled":
        inner = {"type": "principled", "base_color": {"type": "rgb", "value": mat["albedo"]},
                 "roughness": float(mat["roughness"]), "specular": float(mat["specular"]), "metallic": 0.0,
                 "spec_tint": 0.0, "sheen": 0.0, "clearcoat": 0.0, "anisotropic": 0.0, "spec_trans": 0.0}
    elif model == "matfusion":
        a = mat["albedo"]
        inner = {"type": "matfusion_brdf", "albedo_r": float(a[0]), "albedo_g": float(a[1]), "albedo_b": float(a[2]),
                 "roughness": float(mat["roughness"]), "specular": float(mat["specular"])}
    else:
        raise ValueError(model)
    return {"type": "twosided", "bsdf": inner}


def scene_dict(desc, objs, tmp, diffuse_only=False):
    """The Mitsuba scene (no sensor: sensors are passed per render). One `ply` shape per
    object with face_normals (flat facets: exactly the geometry of mesh.ply)."""
    R = desc["render"]
    d = {"type": "scene",
         "integrator": {"type": "path", "max_depth": int(R["max_depth"]), "rr_depth": int(R["rr_depth"]),
                        "hide_emitters": False}}
    for o, V, F, A in objs:
        path = os.path.join(tmp, f"obj_{o['id']}.ply")
        if not os.path.exists(path):
            textured = bool(o["material"].get("texture"))
            geom.write_ply_mesh(path, V, F, vertex_props=[("r", A[:, 0]), ("g", A[:, 1]), ("b", A[:, 2])]
                                if textured else None)
        shape = {"type": "ply", "filename": path, "face_normals": True,
                 "bsdf": bsdf_dict(o["material"], True, diffuse_only)}
        if o["material"]["model"] == "emitter":
            shape["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": o["material"]["emission"]}}
        d[f"obj_{o['id']}"] = shape
    return d


def sensor_dict(C, K, spp, depth=False):
    """Perspective sensor for an OpenCV camera-to-world C: Mitsuba looks down +z with +y up
    and +x left, so to_world = C diag(-1, -1, 1, 1); fov on the x axis from fx (centred
    principal point cx = (W-1)/2); box filter; depth: 1 spp stratified, not jittered (one
    ray through each pixel centre)."""
    C = np.asarray(C, np.float64).reshape(4, 4)
    to_world = C @ np.diag([-1.0, -1.0, 1.0, 1.0])
    fov = math.degrees(2 * math.atan(K["w"] / (2 * K["fx"])))
    sampler = ({"type": "stratified", "sample_count": 1, "jitter": False} if depth
               else {"type": "independent", "sample_count": spp})
    return {"type": "perspective", "fov": fov, "fov_axis": "x", "to_world": mi.ScalarTransform4f(to_world.tolist()),
            "near_clip": NEAR_CLIP, "far_clip": 1000.0, "sampler": sampler,
            "film": {"type": "hdrfilm", "width": K["w"], "height": K["h"], "pixel_format": "rgb",
                     "component_format": "float32", "rfilter": {"type": "box"}}}


def render_rgb(scene, C, K, spp, seed):
    acc = None
    n = max(1, math.ceil(spp / SPP_PASS))
    for k in range(n):
        s = spp // n + (1 if k < spp % n else 0)
        sensor = mi.load_dict(sensor_dict(C, K, s))
        img = np.array(mi.render(scene, sensor=sensor, spp=s, seed=seed * 64 + k), dtype=np.float64)[..., :3]
        acc = img * s if acc is None else acc + img * s
    return (acc / spp).astype(np.float32)


def cam_dirs(K):
    """Unit ray directions (H, W, 3) in camera coordinates through the pixel centres."""
    u, v = np.meshgrid(np.arange(K["w"], dtype=np.float64), np.arange(K["h"], dtype=np.float64))
    d = np.stack([(u - K["cx"]) / K["fx"], (v - K["cy"]) / K["fy"], np.ones_like(u)], -1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def render_depth_aov(scene, C, K):
    """z-depth (H, W) from Mitsuba's aov integrator: it reports the ray distance t from the
    near-plane origin, so z = t (d . forward) + near_clip; 0 where nothing is hit."""
    integ = mi.load_dict({"type": "aov", "aovs": "dd.y:depth"})
    sensor = mi.load_dict(sensor_dict(C, K, 1, depth=True))
    t = np.array(mi.render(scene, sensor=sensor, integrator=integ, spp=1), dtype=np.float64)[..., 0]
    cosf = cam_dirs(K)[..., 2]
    return np.where(t > 0, t * cosf + NEAR_CLIP, 0.0)


def raycast(scene, C, K, id_of_shape):
    """Independent ray cast of the same scene with OpenCV rays from the camera centre:
    z-depth (H, W), object id (H, W) (0 = miss) and face index within the object."""
    C = np.asarray(C, np.float64).reshape(4, 4)
    dc = cam_dirs(K).reshape(-1, 3)
    dw = dc @ C[:3, :3].T
    o = np.repeat(C[:3, 3][None], len(dw), 0)
    ray = mi.Ray3f(mi.Point3f(*(o[:, k].astype(np.float32) for k in range(3))),
                   mi.Vector3f(*(dw[:, k].astype(np.float32) for k in range(3))))
    si = scene.ray_intersect(ray)
    valid = np.array(si.is_valid(), bool)
    t = np.array(si.t, np.float64)
    prim = np.array(si.prim_index, np.int64)
    ids = np.zeros(len(dw), np.int64)
    for s in scene.shapes():
        oid = id_of_shape.get(s.id())
        if oid is None:
            continue
        hit = np.array(si.shape == mi.ShapePtr(s), bool)
        ids[hit & valid] = oid
    z = np.where(valid, t * dc[:, 2], 0.0)
    return z.reshape(K["h"], K["w"]), ids.reshape(K["h"], K["w"]), np.where(valid, prim, -1).reshape(K["h"], K["w"])


# ---------------------------------------------------------------------------
# visibility
# ---------------------------------------------------------------------------
def face_samples(objs):
    """Sample points of every face (centroid and the midpoints between centroid and each
    vertex, a quarter of the face's area each), their object ids and area weights."""
    P, I, Wt = [], [], []
    for o, V, F, _ in objs:
        V = V.astype(np.float64)
        T = V[F]
        c = T.mean(1)
        a = geom.face_areas(V, F) / 4
        for p in (c, (T[:, 0] + c) / 2, (T[:, 1] + c) / 2, (T[:, 2] + c) / 2):
            P.append(p)
            I.append(np.full(len(F), o["id"]))
            Wt.append(a)
    return np.concatenate(P), np.concatenate(I), np.concatenate(Wt)


def mark_seen(seen, P, I, C, K, zmap, idmap):
    """Marks the sample points that frame C sees: the pixel they project to sees the same
    object at the same depth (1 cm + 1 %)."""
    C = np.asarray(C, np.float64).reshape(4, 4)
    Q = (P - C[:3, 3]) @ C[:3, :3]
    z = Q[:, 2]
    ok = z > 0.02
    u = np.full(len(P), -1)
    v = np.full(len(P), -1)
    u[ok] = np.round(K["fx"] * Q[ok, 0] / z[ok] + K["cx"]).astype(int)
    v[ok] = np.round(K["fy"] * Q[ok, 1] / z[ok] + K["cy"]).astype(int)
    ok &= (u >= 0) & (u < K["w"]) & (v >= 0) & (v < K["h"])
    k = np.where(ok)[0]
    good = (idmap[v[k], u[k]] == I[k]) & (np.abs(zmap[v[k], u[k]] - z[k]) < 0.01 + 0.01 * z[k])
    seen[k[good]] = True


def walk_visibility(desc):
    """Without rendering: per object id, the visible_fraction that a render of the
    description records (the same ray casts and face sample points), the largest number of
    pixels it covers in a walk frame, the frames that see it at all and with >= 100 pixels;
    and per frame the camera pitch (degrees above the horizon)."""
    setup()
    cam = desc["camera"]
    K = draw.intrinsics(cam["width"], cam["height"], cam["fov_x_deg"])
    objs = build_objects(desc)
    tmp = tempfile.mkdtemp(prefix="zoo_vis_")
    try:
        scene = mi.load_dict(scene_dict(desc, objs, tmp))
        id_of_shape = {f"obj_{o['id']}": o["id"] for o, _, _, _ in objs}
        P, I, Wt = face_samples(objs)
        seen = np.zeros(len(P), bool)
        nid = max(o["id"] for o, _, _, _ in objs) + 1
        px = []
        pitch = []
        for C in desc["walk"]["poses"]:
            z, ids, _ = raycast(scene, C, K, id_of_shape)
            mark_seen(seen, P, I, C, K, z, ids)
            px.append(np.bincount(ids.ravel(), minlength=nid))
            pitch.append(math.degrees(math.asin(float(np.clip(np.asarray(C).reshape(4, 4)[2, 2], -1, 1)))))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    px = np.array(px)
    out = {}
    for o, _, _, _ in objs:
        sel = I == o["id"]
        out[o["id"]] = {"name": o["name"], "kind": o["kind"],
                        "visible_fraction": round(float((Wt[sel] * seen[sel]).sum() / max(Wt[sel].sum(), 1e-12)), 4),
                        "max_pixels": int(px[:, o["id"]].max()), "frames_seen": int((px[:, o["id"]] > 0).sum()),
                        "frames_100px": int((px[:, o["id"]] >= 100).sum())}
    return out, pitch


# ---------------------------------------------------------------------------
# the render command
# ---------------------------------------------------------------------------
def log(msg):
    print(f"[zoo {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def render_scene(desc, out, command):
    variant = setup()
    t_start = time.time()
    R = desc["render"]
    cam = desc["camera"]
    K = draw.intrinsics(cam["width"], cam["height"], cam["fov_x_deg"])
    name = os.path.basename(os.path.normpath(out))
    desc = dict(desc, name=name, command=command)
    os.makedirs(out, exist_ok=True)
    for sub in ("results", "holdout", "holdout_diffuse", "truth"):
        shutil.rmtree(os.path.join(out, sub), ignore_errors=True)
    objs = build_objects(desc)
    write_meshes(objs, out)
    ext = np.array(desc["room"]["rects"])
    diag = math.hypot(ext[:, 2].max() - ext[:, 0].min(), ext[:, 3].max() - ext[:, 1].min())
    diag = math.hypot(diag, desc["room"]["height"])
    scale = 6553.5 if diag < 9.9 else 5000.0          # 16-bit depth must hold the farthest point
    walk, hold = desc["walk"]["poses"], desc["holdout"]["poses"]
    write_sequence_meta(out, K, walk, scale)
    write_sequence_meta(os.path.join(out, "holdout"), K, hold, scale)
    write_sequence_meta(os.path.join(out, "holdout_diffuse"), K, hold, scale)
    write_json(os.path.join(out, "scene.json"), desc)

    tmp = tempfile.mkdtemp(prefix="zoo_")
    report = {"variant": variant, "mitsuba": mi.__version__, "times_s": {}, "depth_check": {}}
    try:
        scene = mi.load_dict(scene_dict(desc, objs, tmp))
        id_of_shape = {f"obj_{o['id']}": o["id"] for o, _, _, _ in objs}
        P, I, Wt = face_samples(objs)
        seen = np.zeros(len(P), bool)
        dstats = []
        seed0 = int(desc["seed"]) * 1000
        t0 = time.time()
        for k, C in enumerate(walk):
            tf = time.time()
            img = render_rgb(scene, C, K, int(R["spp"]), seed0 + k)
            write_exr(os.path.join(out, "results", f"frame{k:06d}.exr"), img)
            z_aov = render_depth_aov(scene, C, K)
            dimg = np.clip(np.round(z_aov * scale), 0, 65535).astype(np.uint16)
            write_png16(os.path.join(out, "results", f"depth{k:06d}.png"), dimg)
            z_rc, idmap, _ = raycast(scene, C, K, id_of_shape)
            mark_seen(seen, P, I, C, K, z_rc, idmap)
            dstats.append(depth_compare(read_png16(os.path.join(out, "results", f"depth{k:06d}.png")) / scale, z_rc))
            log(f"{name}: walk frame {k + 1}/{len(walk)} {time.time() - tf:.1f}s")
        report["times_s"]["walk"] = round(time.time() - t0, 1)
        report["depth_check"] = summarise_depth(dstats, scale)
        log(f"{name}: depth check {report['depth_check']}")
        t0 = time.time()
        for k, C in enumerate(hold):
            img = render_rgb(scene, C, K, int(R["holdout_spp"]), seed0 + 500 + k)
            write_exr(os.path.join(out, "holdout", "results", f"frame{k:06d}.exr"), img)
            z_aov = render_depth_aov(scene, C, K)
            write_png16(os.path.join(out, "holdout", "results", f"depth{k:06d}.png"),
                        np.clip(np.round(z_aov * scale), 0, 65535).astype(np.uint16))
            log(f"{name}: holdout view {k + 1}/{len(hold)}")
        report["times_s"]["holdout"] = round(time.time() - t0, 1)
        del scene
        t0 = time.time()
        scene_d = mi.load_dict(scene_dict(desc, objs, tmp, diffuse_only=True))
        for k, C in enumerate(hold):
            img = render_rgb(scene_d, C, K, int(R.get("holdout_diffuse_spp", R["holdout_spp"])), seed0 + 700 + k)
            write_exr(os.path.join(out, "holdout_diffuse", "results", f"frame{k:06d}.exr"), img)
            log(f"{name}: holdout_diffuse view {k + 1}/{len(hold)}")
        report["times_s"]["holdout_diffuse"] = round(time.time() - t0, 1)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    write_truth(desc, objs, out, P, I, Wt, seen)
    report["times_s"]["total"] = round(time.time() - t_start, 1)
    report["bytes"] = folder_bytes(out)
    write_json(os.path.join(out, "truth", "render_report.json"), report)
    log(f"{name}: done in {report['times_s']['total']:.0f}s, {report['bytes']['total'] / 1e6:.2f} MB")
    return report


def depth_compare(z_png, z_rc):
    both = (z_png > 0) & (z_rc > 0)
    d = np.abs(z_png - z_rc)[both]
    return {"pixels": int(both.size), "both": int(both.sum()), "only_one": int(((z_png > 0) != (z_rc > 0)).sum()),
            "max": float(d.max()) if d.size else 0.0, "p999": float(np.quantile(d, 0.999)) if d.size else 0.0,
            "over_5mm": int((d > 0.005).sum())}


def summarise_depth(stats, scale):
    """The depth PNGs (aov integrator, quantised by 1/scale) against the ray cast of the mesh
    (OpenCV rays): all but a few pixels (non-watertight edges) agree within quantisation."""
    px = sum(s["pixels"] for s in stats)
    bad = sum(s["over_5mm"] + s["only_one"] for s in stats)
    return {"frames": len(stats), "pixels": px, "pixels_disagreeing_over_5mm_or_hit_miss": bad,
            "fraction_disagreeing": bad / px, "max_p999_abs_m": max(s["p999"] for s in stats),
            "quantisation_m": 0.5 / scale, "passed": bool(bad / px < 1e-3 and max(s["p999"] for s in stats) < 0.002)}


def folder_bytes(out):
    tot, parts = 0, {}
    for root, _, files in os.walk(out):
        for f in files:
            n = os.path.getsize(os.path.join(root, f))
            tot += n
            key = os.path.relpath(root, out).split(os.sep)[0]
            if f.startswith("frame"):
                key += "/frames"
            elif f.startswith("depth"):
                key += "/depth"
            parts[key] = parts.get(key, 0) + n
    return {"total": tot, **parts}


def write_truth(desc, objs, out, P, I, Wt, seen):
    """truth/materials.json: the schema of matfusion's synth write_truth (id, name, albedo,
    roughness, specular, emitter, emission, area_m2) plus model, textured, kind,
    visible_fraction (area fraction seen by any walk frame) and the scene's features."""
    objects = []
    for o, V, F, A in objs:
        m = o["material"]
        areas = geom.face_areas(V.astype(np.float64), F)
        area = float(areas.sum())
        mean_alb = (A[F].mean(axis=1) * areas[:, None]).sum(0) / max(area, 1e-12)
        sel = I == o["id"]
        vis = float((Wt[sel] * seen[sel]).sum() / max(Wt[sel].sum(), 1e-12))
        is_em = m["model"] == "emitter"
        entry = {"id": o["id"], "name": o["name"], "albedo": [round(float(x), 6) for x in mean_alb],
                 "roughness": float(m["roughness"]), "specular": float(m["specular"]), "emitter": is_em,
                 "emission": m["emission"] if is_em else None, "area_m2": round(area, 6), "model": m["model"],
                 "textured": bool(m.get("texture")), "kind": o["kind"], "visible_fraction": round(vis, 4)}
        if m.get("lobe"):
            entry["lobe"] = m["lobe"]
        if o.get("rests_on"):
            entry["rests_on"] = o["rests_on"]
        objects.append(entry)
    never = [e["id"] for e in objects if e["emitter"] and e["visible_fraction"] == 0.0]
    partial = [e["id"] for e in objects if e["kind"] == "window" and 0 < e["visible_fraction"] < 0.5]
    feats = scene_features(desc, objects)
    truth = {"scene": desc["name"], "generator": desc["generator"], "seed": desc["seed"], "preset": desc["preset"],
             "renderer": f"Mitsuba {mi.__version__} ({mi.variant()}), path max_depth {desc['render']['max_depth']} "
                         f"rr_depth {desc['render']['rr_depth']}, box filter",
             "features": feats, "objects": objects, "emitters_never_seen": never,
             "windows_partly_seen": partial,
             "notes": ("albedo: area-weighted mean of the per-vertex truth (truth/albedo.ply); roughness/specular: "
                       "the parameters given to the object's model (diffuse: 1 / 0; principled: Mitsuba's "
                       "principled roughness/specular with metallic 0; matfusion: matfusion_brdf, "
                       "F0 = 0.08 specular, alpha = roughness^2); visible_fraction: share of the area whose "
                       "face sample points a walk frame sees (same object at the same depth in its pixel)")}
    write_json(os.path.join(out, "truth", "materials.json"), truth)
    desc_path = os.path.join(out, "scene.json")
    d = json.load(open(desc_path))
    d["features"] = feats
    write_json(desc_path, d)


def scene_features(desc, objects):
    s = desc["summary"]
    em = [e for e in objects if e["emitter"]]
    lum = [float(np.dot(e["emission"], [0.2126, 0.7152, 0.0722])) for e in em]
    f = []
    f.append("L-shaped room" if s["room"] == "L-shaped" else "box room")
    f.append(f"{len(em)} emitters ({', '.join(sorted(e['kind'] for e in em))}), luminance ratio "
             f"{max(lum) / min(lum):.0f}:1")
    if s["textured_objects"]:
        f.append(f"textured albedo on objects {s['textured_objects']}")
    if s["glossy_principled"]:
        f.append(f"principled glossy objects {s['glossy_principled']}")
    if s["glossy_matfusion"]:
        f.append(f"matfusion_brdf glossy objects {s['glossy_matfusion']}")
    if s["lobes"]:
        f.append("lobes: " + ", ".join(s["lobes"]))
    if s["small_objects"]:
        f.append(f"small objects {s['small_objects']}")
    if s["scanned_meshes"]:
        f.append("scanned meshes: " + ", ".join(s["scanned_meshes"]))
    never = [e["id"] for e in em if e["visible_fraction"] == 0.0]
    if never:
        f.append(f"emitters no walk frame sees: {never}")
    part = [(e["id"], e["visible_fraction"]) for e in objects if e["kind"] == "window" and e["visible_fraction"] < 0.5]
    if part:
        f.append("windows partly seen (id, fraction): " + ", ".join(f"{i} {v:.2f}" for i, v in part))
    return f


# ---------------------------------------------------------------------------
# camera convention check
# ---------------------------------------------------------------------------
def check_camera(seed=7, verbose=True):
    """A tiny emitting sphere at known 3D points must light the pixel
    round(fx X/Z + cx, fy Y/Z + cy): several poses (with roll, off-axis), image sizes with
    W != H, points at sub-pixel offsets away from pixel borders. Returns (passed, rows)."""
    setup()
    rng = np.random.default_rng(seed)
    rows, ok_all = [], True
    for case, (W, H, fov) in enumerate([(256, 192, 70.0), (160, 90, 60.0), (97, 131, 80.0)]):
        K = draw.intrinsics(W, H, fov)
        pos = rng.uniform(-1, 1, 3) + np.array([2.0, 1.0, 1.5])
        C = draw.look_at_pose(pos, pos + np.array([math.cos(case), math.sin(case), -0.3]), roll_deg=15.0 * case - 10)
        C = np.asarray(C)
        for _ in range(4):
            # a target pixel with a sub-pixel offset in (-0.35, 0.35), at depth 1.5-4 m
            u = rng.integers(5, W - 5) + rng.uniform(-0.35, 0.35)
            v = rng.integers(5, H - 5) + rng.uniform(-0.35, 0.35)
            Z = rng.uniform(1.5, 4.0)
            Xc = np.array([(u - K["cx"]) / K["fx"] * Z, (v - K["cy"]) / K["fy"] * Z, Z])
            Pw = C[:3, :3] @ Xc + C[:3, 3]
            r = 0.15 * Z / K["fx"]              # covers ~ a third of a pixel's width
            scene = mi.load_dict({"type": "scene", "integrator": {"type": "path", "max_depth": 1},
                                  "s": {"type": "sphere", "center": Pw.tolist(), "radius": r,
                                        "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 1.0}}}})
            img = np.array(mi.render(scene, sensor=mi.load_dict(sensor_dict(C, K, 64)), spp=64))[..., 0]
            vv, uu = np.unravel_index(np.argmax(img), img.shape)
            want = (int(round(fx_proj(K, C, Pw)[0])), int(round(fx_proj(K, C, Pw)[1])))
            good = (uu, vv) == want and img.max() > 0
            ok_all &= bool(good)
            rows.append({"size": [W, H], "fov": fov, "point": r3(Pw), "expected_px": list(want),
                         "brightest_px": [int(uu), int(vv)], "ok": bool(good)})
            if verbose:
                print(f"  {W}x{H} fov {fov:.0f}: point {np.round(Pw, 3)} expected pixel {want}, "
                      f"brightest {(int(uu), int(vv))} {'OK' if good else 'MISMATCH'}")
    return ok_all, rows


def fx_proj(K, C, Pw):
    Q = (np.asarray(Pw) - C[:3, 3]) @ C[:3, :3]
    return K["fx"] * Q[0] / Q[2] + K["cx"], K["fy"] * Q[1] / Q[2] + K["cy"]


def r3(v):
    return [round(float(x), 4) for x in v]


# ---------------------------------------------------------------------------
# check of a written scene folder, from its files only
# ---------------------------------------------------------------------------
def check_scene(path, every=5):
    """Checks a rendered scene from the files the estimator reads, independently of the
    generator's in-memory state: mesh.ply and truth/albedo.ply hold the same vertices and
    faces; traj.txt lines match the frames; every EXR is finite RGB of the camera's size;
    and the depth PNGs of every `every`-th walk frame (and all held-out views) match a ray
    cast of mesh.ply itself (rebuilt as one Mitsuba mesh) with the OpenCV camera of
    cam_params.json and traj.txt. Returns (passed, report dict)."""
    setup()
    rep, ok = {}, True
    v, F, f = geom.read_ply_full(os.path.join(path, "mesh.ply"))
    va, Fa, fa = geom.read_ply_full(os.path.join(path, "truth", "albedo.ply"))
    V = np.stack([v["x"], v["y"], v["z"]], -1).astype(np.float32)
    same = (np.array_equal(V, np.stack([va["x"], va["y"], va["z"]], -1)) and np.array_equal(F, Fa)
            and np.array_equal(f["object_id"], fa["object_id"]))
    rep["albedo_ply_matches_mesh"] = bool(same)
    ok &= same
    # object vertex blocks are disjoint: no vertex is used by faces of two objects
    owner = np.full(len(V), -1)
    shared = 0
    for oid in np.unique(f["object_id"]):
        used = np.unique(F[f["object_id"] == oid])
        shared += int((owner[used] >= 0).sum())
        owner[used] = oid
    rep["vertices_shared_between_objects"] = shared
    ok &= shared == 0
    mesh = mi.Mesh("zoo_mesh", len(V), len(F))
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(V.ravel())
    params["faces"] = mi.UInt32(F.astype(np.uint32).ravel())
    params.update()
    scene = mi.load_dict({"type": "scene", "mesh": mesh})
    for sub in ("", "holdout", "holdout_diffuse"):
        d = os.path.join(path, sub)
        cam = json.load(open(os.path.join(d, "cam_params.json")))["camera"]
        K = {k: cam[k] for k in ("w", "h", "fx", "fy", "cx", "cy")}
        poses = [np.array([float(x) for x in line.split()]).reshape(4, 4)
                 for line in open(os.path.join(d, "traj.txt")) if line.strip()]
        frames = sorted(x for x in os.listdir(os.path.join(d, "results")) if x.startswith("frame"))
        depths = sorted(x for x in os.listdir(os.path.join(d, "results")) if x.startswith("depth"))
        r = {"poses": len(poses), "frames": len(frames), "depths": len(depths)}
        good = len(frames) == len(poses) and len(depths) in (0, len(poses))
        for name in frames:
            img = np.array(mi.Bitmap(os.path.join(d, "results", name)), dtype=np.float32)
            good &= img.shape == (K["h"], K["w"], 3) and bool(np.isfinite(img).all()) and img.min() >= 0
        stats = []
        step = every if sub == "" else 1
        for k in range(0, len(depths), step):
            z_png = read_png16(os.path.join(d, "results", f"depth{k:06d}.png")) / cam["scale"]
            z_rc, _, _ = raycast(scene, poses[k], K, {})
            stats.append(depth_compare(z_png, z_rc))
        if stats:
            r["depth"] = summarise_depth(stats, cam["scale"])
            good &= r["depth"]["passed"]
        r["passed"] = bool(good)
        ok &= good
        rep[sub or "walk"] = r
    rep["passed"] = bool(ok)
    return ok, rep
