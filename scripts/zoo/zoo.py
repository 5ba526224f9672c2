#!/usr/bin/env python3
"""matfusion's scene zoo: rooms drawn from a seed (or a named preset), rendered by Mitsuba 3
(an independent renderer), written in matfusion's HDR sequence layout with the truth.

  zoo.py draw  (--seed N | --preset NAME) [--generator 1|2] [--width --height --frames --spp
               --holdout-spp --holdout-diffuse-spp --holdout-views]
      prints the scene description (JSON) and nothing else. --generator 1 draws what
      version 1 drew (walks looking at the furniture only: z01, z02, z10 of the zoo).
  zoo.py render (--seed N | --preset NAME | --scene scene.json) --out DIR [same options]
      renders the walk, the held-out views and their diffuse-only version, writes the
      layout (see README.md) and checks the depth PNGs against a ray cast of the mesh.
  zoo.py check-camera
      the numerical check of the camera convention (exit code 0 = passed).
  zoo.py check-scene DIR [--every N]
      checks a written scene from its files (mesh.ply vs truth/albedo.ply, frame counts,
      finite EXRs, depth PNGs against a ray cast of mesh.ply itself); exit code 0 = passed.
  zoo.py visibility (--seed N | --preset NAME | --scene scene.json) [--generator 1|2]
      without rendering: the visible fractions a render would record (ray casts of the walk
      frames) of the ceiling, emitters, windows and small objects, their largest pixel
      counts in a frame, and the walk's look-up frames.
  zoo.py summary --seeds A-B [--vis] [--generator 1|2]
      one line of drawn features per seed (to choose seeds that cover the features);
      --vis adds the visibility line of each seed.

Run it with the repository's .venv (scripts/zoo/install.sh). Everything is deterministic
from the seed: the description is drawn by numpy's default_rng(seed), the renders use
per-frame sampler seeds derived from it.
"""
import argparse
import json
import os
import shlex
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import zoo_draw as draw  # noqa: E402


def render_opts(a):
    r = {}
    for k in ("width", "height", "frames", "spp", "holdout_spp", "holdout_diffuse_spp", "holdout_views"):
        v = getattr(a, k, None)
        if v is not None:
            r[k] = v
    return r


def describe(a):
    if getattr(a, "scene", None):
        d = json.load(open(a.scene))
        r = render_opts(a)
        if r:
            raise SystemExit("--scene re-renders a description as it is: size/frame/spp options are not allowed")
        return d
    if a.preset:
        if a.preset not in draw.PRESETS:
            raise SystemExit(f"unknown preset {a.preset!r}; known: {', '.join(draw.PRESETS)}")
        if getattr(a, "generator", None) is not None:
            raise SystemExit("a preset fixes its generator version (reported: 1, reported_up: 2)")
        return draw.PRESETS[a.preset](render_opts(a))
    if a.seed is None:
        raise SystemExit("give --seed N, --preset NAME or --scene FILE")
    return draw.draw_seed(a.seed, render_opts(a), a.generator or draw.VERSION)


def add_common(p):
    g = p.add_mutually_exclusive_group()
    g.add_argument("--seed", type=int)
    g.add_argument("--preset")
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--frames", type=int)
    p.add_argument("--spp", type=int)
    p.add_argument("--holdout-spp", type=int, dest="holdout_spp")
    p.add_argument("--holdout-diffuse-spp", type=int, dest="holdout_diffuse_spp")
    p.add_argument("--generator", type=int, choices=sorted(draw.GENERATORS),
                   help=f"generator version (default {draw.VERSION}; 1 = walks looking at the furniture only)")
    p.add_argument("--holdout-views", type=int, dest="holdout_views")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("draw")
    add_common(p)
    p = sub.add_parser("render")
    add_common(p)
    p.add_argument("--scene", help="re-render this scene.json")
    p.add_argument("--out", required=True)
    sub.add_parser("check-camera")
    p = sub.add_parser("check-scene")
    p.add_argument("dir")
    p.add_argument("--every", type=int, default=5)
    p = sub.add_parser("visibility")
    add_common(p)
    p.add_argument("--scene", help="a scene.json")
    p = sub.add_parser("summary")
    p.add_argument("--seeds", default="1-20")
    p.add_argument("--vis", action="store_true", help="add the walk's visibility (ray casts, no render)")
    p.add_argument("--generator", type=int, choices=sorted(draw.GENERATORS))
    a = ap.parse_args()

    if a.cmd == "draw":
        json.dump(describe(a), sys.stdout, indent=1)
        print()
    elif a.cmd == "render":
        import zoo_render
        d = describe(a)
        argv = ["scripts/zoo/zoo.py"] + sys.argv[1:]
        if a.seed is not None and a.generator is None and not a.scene:
            argv[2:2] = ["--generator", str(d["version"])]    # the command stays valid when the default moves
        cmd = ".venv/bin/python " + " ".join(shlex.quote(x) for x in argv)
        zoo_render.render_scene(d, a.out, cmd)
    elif a.cmd == "check-camera":
        import zoo_render
        ok, _ = zoo_render.check_camera()
        print("camera check:", "PASSED" if ok else "FAILED")
        sys.exit(0 if ok else 1)
    elif a.cmd == "check-scene":
        import zoo_render
        ok, rep = zoo_render.check_scene(a.dir, a.every)
        print(json.dumps(rep, indent=1))
        print("scene check:", "PASSED" if ok else "FAILED")
        sys.exit(0 if ok else 1)
    elif a.cmd == "visibility":
        print(visibility_line(describe(a), verbose=True))
    elif a.cmd == "summary":
        lo, hi = (int(x) for x in a.seeds.split("-"))
        for s in range(lo, hi + 1):
            try:
                d = draw.draw_seed(s, None, a.generator or draw.VERSION)
            except RuntimeError as e:
                print(f"seed {s}: {e}")
                continue
            print(f"seed {s}: {json.dumps(d['summary'])} flags={json.dumps(d['flags'])}")
            if a.vis:
                print(f"  {visibility_line(d)}", flush=True)


def visibility_line(d, verbose=False):
    """What the walk sees of the ceiling, the emitters and the small objects: visible
    fraction (and the largest pixel count of a frame for small objects and lamps)."""
    import zoo_render
    vis, pitch = zoo_render.walk_visibility(d)
    w = d["walk"]
    up = sum(1 for p in pitch if p >= 20.0)
    things = [v for v in vis.values() if v["kind"] not in ("floor", "ceiling", "wall", "panel", "window")]
    seen = sum(1 for v in things if v["visible_fraction"] >= 0.2)
    parts = [f"up frames (pitch >= 20 deg) {up}/{len(pitch)}",
             f"objects seen >= 0.2 {seen}/{len(things)} (never {sum(1 for v in things if v['visible_fraction'] == 0)})"]
    for i, v in vis.items():
        k = v["kind"]
        if k == "ceiling":
            parts.append(f"ceiling {v['visible_fraction']:.2f}")
        elif k in ("panel", "window"):
            tag = ""
            o = next(o for o in d["objects"] if o["id"] == i)
            if o.get("intended") in ("unseen", "partial"):
                tag = f" [{o['intended']}]"
            parts.append(f"{k} {i} {v['visible_fraction']:.2f}{tag}")
        elif k == "lamp":
            parts.append(f"lamp {i} {v['visible_fraction']:.2f} ({v['max_pixels']} px)")
        elif k == "small":
            parts.append(f"{v['name']} {v['visible_fraction']:.2f} ({v['max_pixels']} px)")
    line = "; ".join(parts)
    if verbose:
        line += "\n" + "\n".join(f"  {i:3d} {v['name']:16s} {v['kind']:9s} visible {v['visible_fraction']:.3f}  "
                                   f"max {v['max_pixels']:5d} px  frames {v['frames_seen']:2d} "
                                   f"(>= 100 px: {v['frames_100px']:2d})" for i, v in vis.items())
        line += "\n  pitch per frame: " + " ".join(f"{p:.0f}" for p in pitch)
        line += f"\n  look-ups: {json.dumps(w.get('look_ups'))}\n  close-ups: {json.dumps(w.get('close_ups'))}"
    return line


if __name__ == "__main__":
    main()
