#!/usr/bin/env python3
"""Writes replay/zoo/README.md from scripts/zoo/scenes.txt and the committed scenes'
scene.json / truth files (render_all.sh calls it after every scene)."""
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, "..", ".."))
ZOO = os.path.join(REPO, "replay", "zoo")

HEAD = """# The scene zoo: rooms rendered by Mitsuba 3

Test scenes for matfusion rendered by an **independent renderer** (Mitsuba 3.9.1, `path`
integrator) instead of matfusion's own path tracer, so that an estimate is not checked against
the model that produced it. Generator, settings and the checks: `scripts/zoo/README.md`.

Each folder is a matfusion HDR sequence (`cam_params.json`, `traj.txt`,
`results/frame%06d.exr` half-float PIZ linear radiance, `results/depth%06d.png` 16-bit z-depth,
`mesh.ply` with per-face `object_id`) plus `holdout/` (held-out views away from the walk,
1024 spp, with depth), `holdout_diffuse/` (the same views with every glossy object replaced by
a diffuse one of its base colour), `truth/` (`materials.json`, `albedo.ply`,
`render_report.json` with timings, sizes and the depth check) and `scene.json` (the full
description and the command that regenerates the scene; `zoo.py render --scene scene.json
--out DIR` re-renders the description as it is).

Objects of a scene are listed in `truth/materials.json`: `model` is `diffuse` (Mitsuba
`diffuse`), `principled` (Mitsuba `principled`, metallic 0: *not* matfusion's model),
`matfusion` (matfusion's own BRDF as the Mitsuba plugin `matfusion_brdf`: the scene's model
mismatch is zero on these) or `emitter`; `visible_fraction` is the share of an object's area
that some walk frame sees; `emitters_never_seen` lists emitters no walk frame sees.

"""


def load(name):
    d = os.path.join(ZOO, name)
    try:
        desc = json.load(open(os.path.join(d, "scene.json")))
        truth = json.load(open(os.path.join(d, "truth", "materials.json")))
        rep = json.load(open(os.path.join(d, "truth", "render_report.json")))
    except (OSError, ValueError):
        return None
    return desc, truth, rep


def main():
    lines = [HEAD, "## Scenes\n",
             "| scene | room | emitters (radiance) | glossy | features | frames / spp | render | size |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    details = []
    for raw in open(os.path.join(HERE, "scenes.txt")):
        raw = raw.strip()
        if not raw or raw.startswith("#"):
            continue
        name, *args = raw.split()
        cmd = f".venv/bin/python scripts/zoo/zoo.py render {' '.join(args)} --out replay/zoo/{name}"
        got = load(name)
        if got is None:
            lines.append(f"| {name} | *not rendered yet* (`{' '.join(args)}`) | | | | | | |")
            continue
        desc, truth, rep = got
        objs = truth["objects"]
        rects = desc["room"]["rects"]
        X = max(r[2] for r in rects)
        Y = max(r[3] for r in rects)
        room = f"{'L' if len(rects) > 1 else 'box'} {X:g}x{Y:g}x{desc['room']['height']:g} m"
        em = ", ".join(f"{o['kind']} {o['id']} ({max(o['emission']):.3g})" for o in objs if o["emitter"])
        gl = ", ".join(f"{o['model'][:4]} {o['id']} r{o['roughness']:.2f}/s{o['specular']:.2f}"
                       for o in objs if o["model"] in ("principled", "matfusion"))
        feats = "; ".join(truth["features"][1:])
        R = desc["render"]
        lines.append(f"| [{name}]({name}) | {room} | {em} | {gl} | {feats} | {R['frames']} / {R['spp']} "
                     f"(held-out {R['holdout_views']} / {R['holdout_spp']}) | {rep['times_s']['total'] / 60:.0f} min | "
                     f"{rep['bytes']['total'] / 1e6:.1f} MB |")
        details.append(f"- **{name}**: `{cmd}`")
    lines += ["", "## Commands", "", "Regenerate a scene (from the repository root, after "
              "`bash scripts/zoo/install.sh`):", ""] + details + [
        "", "All of them, in the background, committing each as it finishes: "
        "`nohup bash scripts/zoo/render_all.sh > out/zoo/render_all.log 2>&1 &`.", ""]
    with open(os.path.join(ZOO, "README.md"), "w") as f:
        f.write("\n".join(lines))
    print(os.path.join(ZOO, "README.md"))


if __name__ == "__main__":
    main()
