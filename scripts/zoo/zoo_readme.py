#!/usr/bin/env python3
"""Writes replay/zoo/README.md from scripts/zoo/scenes.txt and the committed scenes'
scene.json / truth files (render_all.sh calls it after every scene). Scenes not rendered
yet are described from their drawn description (zoo.py draw, deterministic) and marked."""
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, "..", ".."))
ZOO = os.path.join(REPO, "replay", "zoo")
sys.path.insert(0, HERE)

HEAD = """# The scene zoo: rooms rendered by Mitsuba 3

Test scenes for matfusion rendered by an **independent renderer** (Mitsuba 3.9.1, `path`
integrator, max_depth 12, Russian roulette from depth 5, box filter) instead of matfusion's
own path tracer, so that an estimate is not checked against the model that produced it.
Generator, settings and checks: `scripts/zoo/README.md`.

Each folder is a matfusion HDR sequence (`cam_params.json`, `traj.txt`,
`results/frame%06d.exr` half-float PIZ linear radiance, `results/depth%06d.png` 16-bit z-depth,
`mesh.ply` with per-face `object_id`) plus `holdout/` (held-out views away from the walk,
with depth; 1024 spp in generator-1 scenes, 512 in generator-2 scenes), `holdout_diffuse/`
(the same views with every glossy object replaced by a diffuse one of its base colour; 1024 /
256 spp), `truth/` (`materials.json`, `albedo.ply`,
`render_report.json` with timings, sizes and the depth check) and `scene.json` (the full
description and the command that regenerates the scene; `zoo.py render --scene scene.json
--out DIR` re-renders the description as it is).

Objects of a scene are listed in `truth/materials.json`: `model` is `diffuse` (Mitsuba
`diffuse`), `principled` (Mitsuba `principled`, metallic 0: *not* matfusion's model),
`matfusion` (matfusion's own BRDF as the Mitsuba plugin `matfusion_brdf`: no model mismatch
on these objects) or `emitter`; `visible_fraction` is the share of an object's area that some
walk frame sees; `emitters_never_seen` lists the emitters no walk frame sees and
`windows_partly_seen` the windows seen over less than half their area. The same feature list
is in each scene's `truth/materials.json` (`features`) and `scene.json`.

"""

FEATURES = [
    ("L-shaped room", lambda s, t: s["room"] == "L-shaped"),
    ("textured albedo", lambda s, t: bool(s["textured_objects"])),
    ("1 emitter", lambda s, t: s["emitters"] == 1),
    ("4 emitters", lambda s, t: s["emitters"] == 4),
    ("emitter no walk frame sees", lambda s, t: bool(t["emitters_never_seen"]) if t else bool(s["unseen_emitter_intended"])),
    ("window seen over a small fraction of its area (< 0.35)",
     lambda s, t: any(o["kind"] == "window" and o["visible_fraction"] < 0.35 for o in t["objects"]) if t
     else bool(s["partial_window_intended"])),
    ("small objects (cups, frames, handles, small balls)", lambda s, t: bool(s["small_objects"])),
    ("glossy objects with matfusion_brdf", lambda s, t: bool(s["glossy_matfusion"])),
    ("weak sharp lobe (roughness ~0.2, specular ~0.5)", lambda s, t: "weak_sharp" in s["lobes"]),
    ("strong broad lobe (roughness 0.5-0.8, specular 0.8-1)", lambda s, t: "strong_broad" in s["lobes"]),
    ("emitter radiance ratio >= 50:1", lambda s, t: (s["emitter_ratio"] or 1) >= 50),
    ("scanned meshes (bunny, dragon)", lambda s, t: bool(s["scanned_meshes"])),
    ("ceiling seen by the walk (visible fraction >= 0.3)",
     lambda s, t: bool(t) and any(o["kind"] == "ceiling" and o["visible_fraction"] >= 0.3 for o in t["objects"])),
    ("every ceiling panel seen (visible fraction >= 0.3)",
     lambda s, t: bool(t) and any(o["kind"] == "panel" for o in t["objects"])
     and all(o["visible_fraction"] >= 0.3 for o in t["objects"] if o["kind"] == "panel")),
]


def load(name):
    d = os.path.join(ZOO, name)
    try:
        desc = json.load(open(os.path.join(d, "scene.json")))
        truth = json.load(open(os.path.join(d, "truth", "materials.json")))
        rep = json.load(open(os.path.join(d, "truth", "render_report.json")))
    except (OSError, ValueError):
        return None
    return desc, truth, rep


def drawn(args):
    """The description `zoo.py draw ARGS` prints (--seed N / --preset NAME, --generator V)."""
    import zoo_draw
    opt = dict(zip(args[::2], args[1::2]))
    if "--preset" in opt:
        return zoo_draw.PRESETS[opt["--preset"]]()
    return zoo_draw.draw_seed(int(opt["--seed"]), None, int(opt.get("--generator", zoo_draw.VERSION)))


def main():
    lines = [HEAD, "## Scenes\n",
             "| scene | room | emitters: kind id (max radiance) | glossy: model id roughness/specular | features | "
             "frames / spp | render time | size |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    cmds, cover = [], {f: [] for f, _ in FEATURES}
    for raw in open(os.path.join(HERE, "scenes.txt")):
        raw = raw.strip()
        if not raw or raw.startswith("#"):
            continue
        name, *args = raw.split()
        cmds.append(f"- **{name}**: `.venv/bin/python scripts/zoo/zoo.py render {' '.join(args)} "
                    f"--out replay/zoo/{name}`")
        got = load(name)
        if got is None:
            desc = drawn(args)
            s = desc["summary"]
            for f, test in FEATURES:
                if test(s, None):
                    cover[f].append(f"{name}*")
            lines.append(f"| {name} | *not rendered yet* ({s['room']}) | {s['emitters']} "
                         f"({', '.join(s['emitter_kinds'])}) | | planned: see `zoo.py draw {' '.join(args)}` | | | |")
            continue
        desc, truth, rep = got
        for f, test in FEATURES:
            if test(desc["summary"], truth):
                cover[f].append(name)
        objs = truth["objects"]
        rects = desc["room"]["rects"]
        room = (f"{'L' if len(rects) > 1 else 'box'} {max(r[2] for r in rects):g} x {max(r[3] for r in rects):g} x "
                f"{desc['room']['height']:g} m")
        em = ", ".join(f"{o['kind']} {o['id']} ({max(o['emission']):.3g})" for o in objs if o["emitter"])
        gl = ", ".join(f"{o['model'][:4]} {o['id']} {o['roughness']:.2f}/{o['specular']:.2f}"
                       for o in objs if o["model"] in ("principled", "matfusion"))
        feats = "; ".join(truth["features"][1:])
        R = desc["render"]
        lines.append(f"| [{name}]({name}) | {room} | {em} | {gl} | {feats} | {R['frames']} / {R['spp']} "
                     f"(held-out {R['holdout_views']} / {R['holdout_spp']}"
                     f"{', diffuse ' + str(R['holdout_diffuse_spp']) if 'holdout_diffuse_spp' in R else ''}) | {rep['times_s']['total'] / 60:.0f} min | "
                     f"{rep['bytes']['total'] / 1e6:.1f} MB |")
    lines += ["", "## Feature coverage", "",
              "Scenes marked * are not rendered yet (features from their drawn description).", "",
              "| feature | scenes |", "| --- | --- |"]
    lines += [f"| {f} | {', '.join(v) or '-'} |" for f, v in cover.items()]
    lines += ["", "## Commands", "", "Regenerate a scene (from the repository root, after "
              "`bash scripts/zoo/install.sh`):", ""] + cmds + [
        "", "All of them, one after another in the background, committing each as it finishes "
        "(committed scenes are skipped):", "",
        "```sh", "setsid nohup bash scripts/zoo/render_all.sh > out/zoo/render_all.log 2>&1 < /dev/null &", "```", ""]
    with open(os.path.join(ZOO, "README.md"), "w") as f:
        f.write("\n".join(lines))
    print(os.path.join(ZOO, "README.md"))


if __name__ == "__main__":
    main()
