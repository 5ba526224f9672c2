#!/usr/bin/env python3
"""Independent cross-check of matfusion's path tracer against Mitsuba 3.

usage: cross_check.py --matfusion BIN --scene tests/scenes/cornell.json --work DIR
                      [--spp N] [--runs R] [--mitsuba-spp M] [--perturb ID] [--stand-in]

1. `BIN export-scene SCENE --out DIR/export`, read DIR/export/scene.json;
2. build the same scene in Mitsuba 3 (ply shapes with face normals,
   twosided BSDFs, front-side area emitters, `path` integrator with the
   same max_depth, box filter, perspective sensor from the OpenCV camera);
3. render R times with different seeds on both sides (matfusion:
   `BIN render-scene SCENE --camera 0 --spp N/R --seed s --out f.exr`);
4. compare mean radiance per region (4x4 blocks + per object id) per channel:
   PASS iff |mean_mi - mean_mf| <= 4 sqrt(se_mi^2 + se_mf^2) + 0.005 mean
   for every region and channel; writes DIR/report.json, exits 1 on failure.
See README.md in this folder.
"""
import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from mf_env import setup_variant  # noqa: E402

K_SIGMA = 4.0
REL_TOL = 0.005
GRID = (4, 4)          # rows x cols of image blocks
MIN_OBJ_PIXELS = 6     # per-object regions need at least this many fully covered pixels


def log(*a):
    print(*a, flush=True)


def run(cmd):
    log("  $ " + " ".join(cmd))
    t = time.time()
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if r.returncode != 0:
        log(r.stdout)
        raise SystemExit(f"command failed with exit code {r.returncode}: {' '.join(cmd)}")
    return time.time() - t


# ---------------------------------------------------------------------------
# Mitsuba scene
# ---------------------------------------------------------------------------
def mitsuba_sensor_dict(mi, cam, spp, seed=0):
    W, H = int(cam["width"]), int(cam["height"])
    fx, fy, cx, cy = (float(cam[k]) for k in ("fx", "fy", "cx", "cy"))
    if abs(fx - fy) > 1e-6 * fx:
        raise SystemExit(f"non-square pixels (fx={fx}, fy={fy}) are not supported")
    c2w = np.array(cam["c2w"], dtype=float).reshape(4, 4)
    # OpenCV (x right, y down, z fwd) -> Mitsuba (x left, y up, z fwd)
    to_world = c2w @ np.diag([-1.0, -1.0, 1.0, 1.0])
    fov = math.degrees(2.0 * math.atan(W / (2.0 * fx)))
    d = {"type": "perspective", "fov": fov, "fov_axis": "x",
         "to_world": mi.ScalarTransform4f(to_world.tolist()),
         "near_clip": 1e-3, "far_clip": 1e4,
         "sampler": {"type": "independent", "sample_count": spp, "seed": seed},
         "film": {"type": "hdrfilm", "width": W, "height": H, "pixel_format": "rgb",
                  "component_format": "float32", "rfilter": {"type": "box"}}}
    # principal point offset (Mitsuba: in units of the film size, relative to the centre)
    ox = (cx - (W - 1) / 2.0) / W
    oy = (cy - (H - 1) / 2.0) / H
    if abs(ox) > 1e-9 or abs(oy) > 1e-9:
        d["principal_point_offset_x"] = ox
        d["principal_point_offset_y"] = oy
    return d


def build_scene(mi, export_dir, meta, cam, spp, glossy_ok, perturb=None, perturb_factor=1.1):
    d = {"type": "scene",
         "integrator": {"type": "path", "max_depth": int(meta["max_depth"]), "hide_emitters": False},
         "sensor": mitsuba_sensor_dict(mi, cam, spp)}
    for o in meta["objects"]:
        albedo = [float(a) for a in o["albedo"]]
        if perturb is not None and int(o["id"]) == perturb:
            albedo = [a * perturb_factor for a in albedo]
        spec = float(o.get("specular", 0.0) or 0.0)
        # matfusion's model keeps the Schlick term (1 - wo.h)^5 even at specular 0 (the fixed
        # convention F = F0 + (1 - F0)(1 - wo.h)^5): every reflecting object needs the plugin.
        # A material with albedo 0 and specular 0 is a black body in matfusion (no reflection).
        black = max(albedo) <= 0.0 and spec == 0.0
        if black or not glossy_ok:
            inner = {"type": "diffuse", "reflectance": {"type": "rgb", "value": albedo}}
        else:
            inner = {"type": "matfusion_brdf", "albedo_r": albedo[0], "albedo_g": albedo[1],
                     "albedo_b": albedo[2], "roughness": float(o.get("roughness", 1.0)),
                     "specular": spec}
        shape = {"type": "ply", "filename": os.path.join(export_dir, o["ply"]),
                 "face_normals": True, "bsdf": {"type": "twosided", "bsdf": inner}}
        if o.get("emission") is not None and max(o["emission"]) > 0:
            shape["emitter"] = {"type": "area",
                                "radiance": {"type": "rgb", "value": [float(e) for e in o["emission"]]}}
        d[f"obj_{o['id']}"] = shape
    return mi.load_dict(d)


def check_camera_rays(mi, dr, scene, cam):
    """Empirical orientation check: Mitsuba's primary rays through pixel
    centres must equal the OpenCV rays c2w * ((u-cx)/fx, (v-cy)/fy, 1)."""
    W, H = int(cam["width"]), int(cam["height"])
    c2w = np.array(cam["c2w"], dtype=float).reshape(4, 4)
    us = np.array([0, W - 1, 0, W - 1, W // 3, (W - 1) / 2], dtype=float)
    vs = np.array([0, 0, H - 1, H - 1, 2 * H // 3, (H - 1) / 2], dtype=float)
    sensor = scene.sensors()[0]
    worst = 0.0
    for u, v in zip(us, vs):
        pos = mi.Point2f(float((u + 0.5) / W), float((v + 0.5) / H))
        ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
        dm = np.array([ray.d.x, ray.d.y, ray.d.z], dtype=float).reshape(3)
        om = np.array([ray.o.x, ray.o.y, ray.o.z], dtype=float).reshape(3)
        dc = c2w[:3, :3] @ np.array([(u - float(cam["cx"])) / float(cam["fx"]),
                                     (v - float(cam["cy"])) / float(cam["fy"]), 1.0])
        dc /= np.linalg.norm(dc)
        # the ray starts on the near plane; its origin must lie on the line eye + t d
        oc = om - c2w[:3, 3]
        worst = max(worst, np.linalg.norm(dm - dc), np.linalg.norm(oc - np.dot(oc, dc) * dc))
    if worst > 1e-4:
        raise SystemExit(f"camera convention mismatch: Mitsuba rays differ from OpenCV rays by {worst:.3g}")
    return worst


def object_coverage(mi, dr, scene, meta, cam, sub=8):
    """Per pixel fraction of the footprint covered by each object (primary hits
    on a sub x sub stratified grid; 4 x 4 in scalar variants); returns (H, W, n_objects+1), last = miss."""
    W, H = int(cam["width"]), int(cam["height"])
    sensor = scene.sensors()[0]
    by_name = {f"obj_{o['id']}": k for k, o in enumerate(meta["objects"])}
    if mi.variant().startswith("scalar"):
        sub = 4
        ids = np.full((H * sub, W * sub), len(meta["objects"]), dtype=np.int64)
        for i in range(H * sub):
            for j in range(W * sub):
                ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f((j + 0.5) / (W * sub), (i + 0.5) / (H * sub)),
                                           mi.Point2f(0.5, 0.5))
                si = scene.ray_intersect(ray)
                if si.is_valid():
                    ids[i, j] = by_name.get(si.shape.id(), len(meta["objects"]))
        cov = np.zeros((H, W, len(meta["objects"]) + 1))
        for k in range(len(meta["objects"]) + 1):
            cov[..., k] = (ids == k).reshape(H, sub, W, sub).mean(axis=(1, 3))
        return cov
    j, i = np.meshgrid(np.arange(W * sub), np.arange(H * sub))
    px = ((j + 0.5) / (W * sub)).ravel().astype(np.float32)
    py = ((i + 0.5) / (H * sub)).ravel().astype(np.float32)
    ray, _ = sensor.sample_ray(mi.Float(0.0), mi.Float(0.5), mi.Point2f(px, py), mi.Point2f(0.5))
    si = scene.ray_intersect(ray)
    shapes = scene.shapes()
    ids = np.full(px.shape[0], len(meta["objects"]), dtype=np.int64)
    for s in shapes:
        k = by_name.get(s.id())
        if k is None:
            continue
        hit = np.array(dr.eq(si.shape, mi.ShapePtr(s)) if hasattr(dr, "eq") else (si.shape == mi.ShapePtr(s)))
        ids[hit.astype(bool) & np.array(si.is_valid()).astype(bool)] = k
    ids = ids.reshape(H * sub, W * sub)
    cov = np.zeros((H, W, len(meta["objects"]) + 1))
    for k in range(len(meta["objects"]) + 1):
        cov[..., k] = (ids == k).reshape(H, sub, W, sub).mean(axis=(1, 3))
    return cov


def render_mitsuba(mi, scene, spp, seeds):
    imgs = []
    for s in seeds:
        img = np.array(mi.render(scene, spp=spp, seed=s), dtype=np.float64)[..., :3]
        imgs.append(img)
    return np.stack(imgs)


def read_exr(mi, path):
    bmp = mi.Bitmap(path)
    a = np.array(bmp, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None].repeat(3, axis=2)
    return a[..., :3]


# ---------------------------------------------------------------------------
# statistics
# ---------------------------------------------------------------------------
def region_stats(imgs, mask):
    """imgs: (R, H, W, 3) renders of equal spp; mask: (H, W) bool.
    Returns mean (3,), se (3,): se = max(spread of the R region means,
    pixel-wise estimate assuming independent pixels)."""
    R = imgs.shape[0]
    n = mask.sum()
    px = imgs[:, mask, :]                      # (R, n, 3)
    per_run = px.mean(axis=1)                  # (R, 3)
    mean = per_run.mean(axis=0)
    se_spread = per_run.std(axis=0, ddof=1) / math.sqrt(R)
    se_pixel = np.sqrt(px.var(axis=0, ddof=1).sum(axis=0) / R) / n
    return mean, np.maximum(se_spread, se_pixel)


def regions(H, W, cov, meta):
    out = []
    rb = np.linspace(0, H, GRID[0] + 1).round().astype(int)
    cb = np.linspace(0, W, GRID[1] + 1).round().astype(int)
    for r in range(GRID[0]):
        for c in range(GRID[1]):
            m = np.zeros((H, W), bool)
            m[rb[r]:rb[r + 1], cb[c]:cb[c + 1]] = True
            out.append((f"block r{r} c{c}", m))
    if cov is not None:
        for k, o in enumerate(meta["objects"]):
            m = cov[..., k] >= 0.999
            # erode by one pixel: the coverage grid cannot see slivers thinner than 1/sub
            e = m.copy()
            e[1:, :] &= m[:-1, :]; e[:-1, :] &= m[1:, :]
            e[:, 1:] &= m[:, :-1]; e[:, :-1] &= m[:, 1:]
            m = e
            if m.sum() >= MIN_OBJ_PIXELS:
                out.append((f"obj {o['id']} {o.get('name', '')}"[:24], m))
    out.append(("whole image", np.ones((H, W), bool)))
    return out


def orientation_summary(img, W):
    left = img[:, : W // 3].mean(axis=(0, 1))
    right = img[:, -(W // 3):].mean(axis=(0, 1))
    return left, right


# ---------------------------------------------------------------------------
def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--matfusion", required=False, help="path to the matfusion binary")
    ap.add_argument("--scene", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--spp", type=int, default=2048, help="total matfusion spp (split over --runs)")
    ap.add_argument("--mitsuba-spp", type=int, default=None, help="total Mitsuba spp (default: 2 x --spp)")
    ap.add_argument("--runs", type=int, default=8, help="independent renders per side (for the standard error)")
    ap.add_argument("--camera", type=int, default=0)
    ap.add_argument("--perturb", type=int, default=None, metavar="ID",
                    help="debug: scale the albedo of object ID by --perturb-factor in the Mitsuba scene only")
    ap.add_argument("--perturb-factor", type=float, default=1.1)
    ap.add_argument("--stand-in", action="store_true",
                    help="development only: no matfusion; export with fake_export.py and let a second, "
                         "independently seeded Mitsuba render play matfusion (self-consistency)")
    a = ap.parse_args()
    t0 = time.time()

    variant = setup_variant()
    import drjit as dr
    import mitsuba as mi
    glossy_ok = variant.startswith("llvm") or variant.startswith("cuda")
    if glossy_ok:
        import mf_bsdf
        mf_bsdf.register()
    log(f"Mitsuba {mi.__version__}, variant {variant}")

    work = os.path.abspath(a.work)
    os.makedirs(work, exist_ok=True)
    scene_path = os.path.abspath(a.scene)
    src = json.load(open(scene_path))
    has_glossy = any(float(o.get("specular", 0.0) or 0.0) > 0 for o in src["objects"])
    skipped_glossy = False
    if has_glossy and not glossy_ok:
        # Without a JIT variant the Python BSDF is impractical: compare a
        # diffuse-only version of the scene (specular := 0) on both sides.
        skipped_glossy = True
        for o in src["objects"]:
            o["specular"] = 0.0
        scene_path = os.path.join(work, "scene_diffuse_only.json")
        json.dump(src, open(scene_path, "w"), indent=1)
        # relative mesh paths must still resolve
        for o in src["objects"]:
            if o["shape"]["type"] == "mesh":
                raise SystemExit("diffuse-only fallback does not support mesh shapes with relative paths")
        log("!" * 72)
        log("!! scalar variant: GLOSSY PART SKIPPED - comparing the scene with specular = 0 everywhere")
        log("!" * 72)

    # 1. export
    export_dir = os.path.join(work, "export")
    if os.path.isdir(export_dir):
        shutil.rmtree(export_dir)
    timings = {}
    if a.stand_in:
        log("!! --stand-in: matfusion is NOT exercised (development self-consistency run)")
        timings["export"] = run([sys.executable, os.path.join(HERE, "fake_export.py"), scene_path,
                                 "--out", export_dir])
    else:
        if not a.matfusion:
            raise SystemExit("--matfusion is required (or --stand-in)")
        timings["export"] = run([a.matfusion, "export-scene", scene_path, "--out", export_dir])
    meta = json.load(open(os.path.join(export_dir, "scene.json")))
    cam = meta["cameras"][a.camera]
    W, H = int(cam["width"]), int(cam["height"])
    log(f"scene {meta.get('name')}: {len(meta['objects'])} objects, max_depth {meta['max_depth']}, "
        f"camera {cam['name']} {W}x{H} fx={float(cam['fx']):.3f} cx={float(cam['cx'])} cy={float(cam['cy'])}")

    R = a.runs
    spp_f = max(1, a.spp // R)
    spp_m = max(1, (a.mitsuba_spp or 2 * a.spp) // R)

    # 2. Mitsuba scene, camera check, coverage
    t = time.time()
    scene = build_scene(mi, export_dir, meta, cam, spp_m, glossy_ok, a.perturb, a.perturb_factor)
    cam_err = check_camera_rays(mi, dr, scene, cam)
    log(f"camera rays: Mitsuba vs OpenCV convention max deviation {cam_err:.2e}")
    try:
        cov = object_coverage(mi, dr, scene, meta, cam)
    except Exception as e:          # per-object regions are optional
        log(f"per-object regions unavailable: {e}")
        cov = None
    timings["mitsuba_setup"] = time.time() - t
    if a.perturb is not None:
        log(f"!! --perturb: albedo of object {a.perturb} scaled by {a.perturb_factor} in the Mitsuba scene")

    # 3. renders
    t = time.time()
    img_m = render_mitsuba(mi, scene, spp_m, [1000 + k for k in range(R)])
    timings["mitsuba_render"] = time.time() - t
    t = time.time()
    if a.stand_in:
        ref = build_scene(mi, export_dir, meta, cam, spp_f, glossy_ok)
        img_f = render_mitsuba(mi, ref, spp_f, [2000 + k for k in range(R)])
    else:
        fs = []
        for k in range(R):
            out = os.path.join(work, f"matfusion_seed{k + 1}.exr")
            run([a.matfusion, "render-scene", scene_path, "--camera", str(a.camera), "--spp", str(spp_f),
                 "--seed", str(k + 1), "--out", out])
            fs.append(read_exr(mi, out))
        img_f = np.stack(fs)
    timings["matfusion_render"] = time.time() - t
    if img_f.shape[1:3] != (H, W):
        raise SystemExit(f"matfusion image is {img_f.shape[2]}x{img_f.shape[1]}, expected {W}x{H}")
    mi.Bitmap(img_m.mean(0).astype(np.float32)).write(os.path.join(work, "mitsuba.exr"))
    mi.Bitmap(img_f.mean(0).astype(np.float32)).write(os.path.join(work, "matfusion.exr"))
    for name, img in (("mitsuba", img_m.mean(0)), ("matfusion", img_f.mean(0))):
        tm = np.clip(img / (1 + img), 0, 1) ** (1 / 2.2)
        mi.Bitmap((tm * 255).astype(np.uint8), mi.Bitmap.PixelFormat.RGB).write(os.path.join(work, f"{name}.png"))

    # orientation (informative; the block comparison would catch a flip)
    orient = {}
    for name, img in (("mitsuba", img_m.mean(0)), ("matfusion", img_f.mean(0))):
        l, r = orientation_summary(img, W)
        orient[name] = {"left_third_rgb": l.tolist(), "right_third_rgb": r.tolist()}
        log(f"orientation {name:9s}: left third R-G {l[0] - l[1]:+.4f}, right third R-G {r[0] - r[1]:+.4f}")

    # 4. compare
    rows, ok = [], True
    log("")
    log(f"rule: |mi - mf| <= {K_SIGMA} * sqrt(se_mi^2 + se_mf^2) + {REL_TOL} * (mi + mf)/2, per channel")
    log(f"{'region':26s} {'ch':2s} {'mitsuba':>10s} {'matfusion':>10s} {'diff':>10s} {'sigma':>7s} {'tol':>9s}  ok")
    worst_sigma, worst_rel = 0.0, 0.0
    for name, mask in regions(H, W, cov, meta):
        mm, sm = region_stats(img_m, mask)
        mf, sf = region_stats(img_f, mask)
        for c, ch in enumerate("RGB"):
            diff = mm[c] - mf[c]
            se = math.sqrt(sm[c] ** 2 + sf[c] ** 2)
            tol = K_SIGMA * se + REL_TOL * 0.5 * abs(mm[c] + mf[c])
            sig = diff / se if se > 0 else (0.0 if diff == 0 else float("inf"))
            good = abs(diff) <= tol
            ok &= good
            worst_sigma = max(worst_sigma, abs(sig))
            if abs(mf[c]) > 1e-6:
                worst_rel = max(worst_rel, abs(diff) / abs(0.5 * (mm[c] + mf[c])))
            rows.append({"region": name, "pixels": int(mask.sum()), "channel": ch,
                         "mitsuba": mm[c], "mitsuba_se": sm[c], "matfusion": mf[c], "matfusion_se": sf[c],
                         "diff": diff, "sigma": sig, "tolerance": tol, "pass": bool(good)})
            log(f"{name:26s} {ch:2s} {mm[c]:10.5f} {mf[c]:10.5f} {diff:+10.5f} {sig:+7.2f} {tol:9.5f}  "
                f"{'ok' if good else 'FAIL'}")
    timings["total"] = time.time() - t0
    report = {"pass": bool(ok), "variant": variant, "mitsuba_version": mi.__version__,
              "glossy_compared": bool(has_glossy and not skipped_glossy), "glossy_skipped": skipped_glossy,
              "stand_in": a.stand_in, "perturb": a.perturb, "perturb_factor": a.perturb_factor,
              "scene": os.path.abspath(a.scene), "camera": cam["name"], "width": W, "height": H,
              "max_depth": meta["max_depth"], "runs": R, "spp_per_run": {"mitsuba": spp_m, "matfusion": spp_f},
              "rule": f"|mi-mf| <= {K_SIGMA}*sqrt(se_mi^2+se_mf^2) + {REL_TOL}*mean",
              "camera_ray_max_deviation": cam_err, "orientation": orient,
              "max_abs_sigma": worst_sigma, "max_rel_diff": worst_rel,
              "n_checks": len(rows), "n_failed": sum(not r["pass"] for r in rows),
              "timings_s": timings, "regions": rows}
    json.dump(report, open(os.path.join(work, "report.json"), "w"), indent=1)
    log("")
    log(f"max |sigma| {worst_sigma:.2f}, max relative difference {100 * worst_rel:.2f}%, "
        f"{report['n_failed']} of {len(rows)} checks failed; total {timings['total']:.1f} s "
        f"(mitsuba {timings['mitsuba_render']:.1f} s, matfusion {timings['matfusion_render']:.1f} s)")
    if skipped_glossy:
        log("NOTE: glossy part skipped (scalar variant): diffuse-only comparison")
    log(f"cross-check {'PASSED' if ok else 'FAILED'}; report: {os.path.join(work, 'report.json')}")
    log(f"cross-check: {len(rows) - report['n_failed']} passed, {report['n_failed']} failed")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
