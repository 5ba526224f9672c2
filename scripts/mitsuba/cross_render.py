#!/usr/bin/env python3
"""Cross-renderer check of matfusion's Mitsuba 3 export.

usage: cross_render.py --matfusion BIN --seq SEQ --estimate DIR --work WORK
                       [--spp N] [--views K] [--max-excess E] [--perturb ID]

The estimate DIR is a replay's output folder (materials.json, albedo.ply and
the Mitsuba scene mitsuba/scene.xml that every snapshot writes). The held-out
views of SEQ (SEQ/holdout/traj.txt, SEQ/holdout/cam_params.json) are rendered

  1. by Mitsuba 3 from DIR/mitsuba/scene.xml as it is, the camera given as
     the scene's own parameters (to_world, fov, ppx, ppy, width, height, spp),
     computed here from the OpenCV pose independently of matfusion's writer;
  2. by `BIN render SEQ --materials DIR` (matfusion's path tracer), twice with
     different seeds (the second measures matfusion's own noise floor);

and compared with `BIN eval` (HDR-FLIP, mean over pixels and views):

  * agreement: HDR-FLIP(reference = Mitsuba, test = matfusion seed 1);
  * noise floor: HDR-FLIP(reference = matfusion seed 2, test = matfusion seed 1).

PASS iff the agreement exceeds the noise floor by at most --max-excess (the
floor grows as spp falls; the excess is what the two renderers' models and
the export add). Also checked: the scene's default sensor (loaded without
overrides) is the camera of the view recorded in DIR/materials.json.
WORK/report.json holds the figures, the threshold, the variant and the
per-view values. With --perturb ID
the Mitsuba scene is rewritten with object ID's albedo halved (debug: shows the
check fails when the export is wrong). Exit code 0 = pass, 1 = fail.
"""
import argparse
import json
import math
import os
import re
import shutil
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from mf_env import setup_variant  # noqa: E402
from cross_check import log, run  # noqa: E402

# Held in CI. Measured 2026-12-17 on the shipped sample (README, "Mitsuba 3 export"):
# excess 0.0074 at 1024 spp over 5 views, 0.0035 at 256 spp over 2; the satin ball's albedo
# halved in the Mitsuba scene only (--perturb 11): 0.0325.
DEFAULT_MAX_EXCESS = 0.012


def read_views(seq, k):
    cam = json.load(open(os.path.join(seq, "holdout", "cam_params.json")))["camera"]
    rows = [l.split() for l in open(os.path.join(seq, "holdout", "traj.txt")) if l.strip()]
    if len(rows) < k:
        raise SystemExit(f"{seq}/holdout/traj.txt has {len(rows)} poses, {k} asked for")
    poses = [np.array([float(v) for v in r], dtype=float).reshape(4, 4) for r in rows[:k]]
    return cam, poses


def sensor_params(cam, c2w, spp):
    """The scene's sensor parameters (see matfusion::export::mitsuba) for an OpenCV pose."""
    W, H = int(cam["w"]), int(cam["h"])
    fx, cx, cy = float(cam["fx"]), float(cam["cx"]), float(cam["cy"])
    to_world = c2w @ np.diag([-1.0, -1.0, 1.0, 1.0])
    return {
        "to_world": " ".join(repr(float(v)) for v in to_world.reshape(-1)),
        "fov": repr(math.degrees(2.0 * math.atan(W / (2.0 * fx)))),
        "ppx": repr((cx - (W - 1) / 2.0) / W),
        "ppy": repr((cy - (H - 1) / 2.0) / H),
        "width": str(W),
        "height": str(H),
        "spp": str(spp),
    }


def perturbed_scene(scene_dir, obj):
    """A copy of the scene with object `obj`'s albedo halved (mesh_attribute scale 0.5)."""
    xml = open(os.path.join(scene_dir, "scene.xml")).read()
    pat = re.compile(r'(<shape type="ply" id="object_%d">.*?</shape>)' % obj, re.S)
    m = pat.search(xml)
    if not m:
        raise SystemExit(f"--perturb {obj}: no such object in the scene")
    block = m.group(1).replace(
        '<string name="name" value="vertex_color"/>',
        '<string name="name" value="vertex_color"/><float name="scale" value="0.5"/>')
    path = os.path.join(scene_dir, "scene_perturbed.xml")
    open(path, "w").write(xml[:m.start()] + block + xml[m.end():])
    return path


def mean_hdr_flip(matfusion, ref, test, out):
    run([matfusion, "eval", "--reference", ref, "--test", test, "--out", out])
    rep = json.load(open(os.path.join(out, "report.json")))
    s = rep["sets"][0]
    if s["missing"]:
        raise SystemExit(f"eval {test} against {ref}: missing {s['missing']}")
    return s["hdr_flip"]["mean"], [f["hdr_flip"] for f in s["frames"]]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--matfusion", required=True)
    ap.add_argument("--seq", required=True)
    ap.add_argument("--estimate", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--spp", type=int, default=1024)
    ap.add_argument("--views", type=int, default=5)
    ap.add_argument("--max-excess", type=float, default=DEFAULT_MAX_EXCESS)
    ap.add_argument("--perturb", type=int)
    a = ap.parse_args()

    variant = setup_variant()
    import mitsuba as mi

    work = os.path.abspath(a.work)
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    scene_dir = os.path.abspath(os.path.join(a.estimate, "mitsuba"))
    scene_xml = os.path.join(scene_dir, "scene.xml")
    if not os.path.exists(scene_xml):
        raise SystemExit(f"{scene_xml} does not exist (run `matfusion replay` or `matfusion export` first)")
    if a.perturb is not None:
        scene_xml = perturbed_scene(scene_dir, a.perturb)
    cam, poses = read_views(a.seq, a.views)

    # 0. The default sensor is the recorded view's camera.
    view = json.load(open(os.path.join(a.estimate, "materials.json"))).get("view")
    if view is not None:
        c2w = np.array(view["camera_to_world"], dtype=float).reshape(4, 4)
        want = c2w @ np.diag([-1.0, -1.0, 1.0, 1.0])
        sensor = mi.load_file(scene_xml).sensors()[0]
        got = np.array(sensor.world_transform().matrix, dtype=float).reshape(4, 4)
        err = float(np.abs(got - want).max())
        film = sensor.film().size()
        k = view["intrinsics"]
        if err > 1e-4 or (int(film[0]), int(film[1])) != (k["width"], k["height"]):
            raise SystemExit(f"default sensor: to_world off by {err}, film {film} for view {view}")
        log(f"  default sensor = frame {view['frame']}'s camera (to_world within {err:.1e})")
    log(f"cross-render: {scene_xml}, {len(poses)} held-out views of {a.seq}, {a.spp} spp, variant {variant}")

    # 1. Mitsuba, from the exported XML.
    mi_dir = os.path.join(work, "mitsuba")
    os.makedirs(mi_dir)
    t = time.time()
    for k, c2w in enumerate(poses):
        scene = mi.load_file(scene_xml, **sensor_params(cam, c2w, a.spp))
        img = mi.render(scene, seed=1000 + k)
        mi.Bitmap(img).write(os.path.join(mi_dir, f"frame{k:06d}.exr"))
    t_mi = time.time() - t
    log(f"  Mitsuba: {len(poses)} views in {t_mi:.1f} s")

    # 2. matfusion, twice.
    traj = os.path.join(a.seq, "holdout", "traj.txt")
    camf = os.path.join(a.seq, "holdout", "cam_params.json")
    t_mf = []
    for seed in (1, 2):
        t_mf.append(run([a.matfusion, "render", a.seq, "--materials", a.estimate, "--poses", traj, "--cam", camf,
                         "--frames", str(len(poses)), "--spp", str(a.spp), "--seed", str(seed),
                         "--out", os.path.join(work, f"matfusion_seed{seed}")]))

    # 3. HDR-FLIP.
    agree, per_view = mean_hdr_flip(a.matfusion, mi_dir, os.path.join(work, "matfusion_seed1"),
                                    os.path.join(work, "eval_mitsuba"))
    floor, per_view_floor = mean_hdr_flip(a.matfusion, os.path.join(work, "matfusion_seed2"),
                                          os.path.join(work, "matfusion_seed1"), os.path.join(work, "eval_noise"))
    # Mean radiance ratio (a bias check FLIP does not show directly).
    ratios = []
    for k in range(len(poses)):
        m = np.array(mi.Bitmap(os.path.join(mi_dir, f"frame{k:06d}.exr")))
        f = np.array(mi.Bitmap(os.path.join(work, "matfusion_seed1", f"frame{k:06d}.exr")))[..., :3]
        ratios.append(float(f.mean() / max(m[..., :3].mean(), 1e-12)))
    ok = agree - floor <= a.max_excess
    report = {
        "scene": scene_xml, "variant": variant, "spp": a.spp, "views": len(poses),
        "hdr_flip_mitsuba_vs_matfusion": agree, "per_view": per_view,
        "hdr_flip_noise_floor": floor, "per_view_noise_floor": per_view_floor,
        "mean_radiance_ratio_matfusion_over_mitsuba": ratios,
        "excess": agree - floor, "max_excess": a.max_excess, "pass": ok, "perturb": a.perturb,
        "seconds": {"mitsuba": t_mi, "matfusion": t_mf},
    }
    json.dump(report, open(os.path.join(work, "report.json"), "w"), indent=2)
    log("  view  HDR-FLIP(mitsuba, matfusion)  noise floor  mean radiance matfusion/mitsuba")
    for k in range(len(poses)):
        log(f"  {k:4d}  {per_view[k]:27.4f}  {per_view_floor[k]:11.4f}  {ratios[k]:.4f}")
    log(f"cross-render: HDR-FLIP {agree:.4f}, noise floor {floor:.4f}, excess {agree - floor:.4f} "
        f"(at most {a.max_excess}): " + ("PASS" if ok else "FAIL"))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
