"""Opens a run's materials.glb in Blender (bpy, scripts/blender/install.sh) as a user would,
and checks what Blender makes of it:

- the import works, and the capture's camera (the file's first camera) is there; the script
  reports whether the importer made it the scene camera, and makes it so;
- the room is upright: the floor object's (--floor-object) area-weighted face normal is
  Blender's +Z (its up) within 2 degrees;
- a Cycles render of the capture's view agrees with `matfusion render` of the same view:
  per object, the mean radiance over the pixels that see it (object ids from Blender's own
  ray casts through the pixel centres, one pixel of erosion at object borders), for every
  Lambertian object within --tolerance once two-sided emission is accounted for. Cycles
  emits from both sides of an emissive surface, matfusion from the front only: the render
  is made twice, as imported and with each emitter's strength masked by Blender's
  Backfacing attribute (the fix docs/exports.md gives users), and both are reported.

Exits 1 when a check fails. Prints the per-object table (and writes it as JSON to
WORK/blender_check.json). `--strip rotation|camera` imports a copy of the file without its
root rotation or its cameras (CI's negative controls: the checks must then fail), and
`--no-render` skips the renders.

Usage: .venv-blender/bin/python scripts/blender/check.py --run RUN_DIR --seq SEQ \
           --matfusion target/release/matfusion --work DIR [--floor-object 1] [--spp 256]
"""
import argparse
import json
import math
import os
import struct
import shutil
import subprocess
import sys
import time

import bpy
import numpy as np
from mathutils import Vector


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", required=True, help="a run's output folder (materials.glb, materials.json)")
    ap.add_argument("--seq", required=True, help="the sequence the run replayed (for matfusion render)")
    ap.add_argument("--matfusion", required=True, help="the matfusion binary")
    ap.add_argument("--work", required=True, help="scratch folder")
    ap.add_argument("--floor-object", type=int, default=1, help="object id of the floor (default 1)")
    ap.add_argument("--spp", type=int, default=256, help="samples per pixel of both renders")
    ap.add_argument("--max-depth", type=int, default=16, help="path vertices of both renders")
    ap.add_argument("--tolerance", type=float, default=0.05,
                    help="largest relative difference of a Lambertian object's mean radiance")
    ap.add_argument("--min-pixels", type=int, default=20, help="objects with fewer interior pixels are not judged")
    ap.add_argument("--strip", choices=["rotation", "camera"], help="import a copy without the root rotation or the cameras")
    ap.add_argument("--no-render", action="store_true", help="only the import, camera and floor checks")
    return ap.parse_args()


def stripped_copy(src, dst, what):
    """A copy of the GLB `src` without its root node's rotation or without its cameras."""
    data = open(src, "rb").read()
    jl = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + jl])
    if what == "rotation":
        doc["nodes"][0].pop("rotation", None)
    else:
        doc.pop("cameras", None)
        doc["nodes"] = [n for n in doc["nodes"] if "camera" not in n]
        doc["nodes"][0]["children"] = [1]
    text = json.dumps(doc).encode()
    text += b" " * ((4 - len(text) % 4) % 4)
    rest = data[20 + jl:]
    out = bytearray(data[:12]) + struct.pack("<I", len(text)) + b"JSON" + text + rest
    struct.pack_into("<I", out, 8, len(out))
    open(dst, "wb").write(out)


def lum(c):
    """BT.709 luminance of linear RGB."""
    return 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]


def load_exr(path):
    """Linear RGB of an EXR as an (h, w, 3) array, top row first."""
    img = bpy.data.images.load(os.path.abspath(path), check_existing=False)
    img.colorspace_settings.name = "Non-Color"
    w, h = img.size
    px = np.array(img.pixels[:], dtype=np.float64).reshape(h, w, 4)[::-1, :, :3]
    bpy.data.images.remove(img)
    return px


def matfusion_render(a, view, w, h):
    """`matfusion render` of the capture's view with a centred principal point (glTF cameras,
    hence Blender's, have none)."""
    os.makedirs(a.work, exist_ok=True)
    k = view["intrinsics"]
    traj = os.path.join(a.work, "view_traj.txt")
    cam = os.path.join(a.work, "view_cam.json")
    with open(traj, "w") as f:
        f.write(" ".join(f"{x:.9e}" for x in view["camera_to_world"]) + "\n")
    with open(cam, "w") as f:
        json.dump({"camera": {"w": w, "h": h, "fx": k["fx"], "fy": k["fy"],
                              "cx": (w - 1) / 2, "cy": (h - 1) / 2}}, f)
    out = os.path.join(a.work, "matfusion")
    subprocess.run([a.matfusion, "render", a.seq, "--materials", a.run, "--poses", traj, "--cam", cam,
                    "--out", out, "--spp", str(a.spp), "--max-depth", str(a.max_depth)],
                   check=True, stdout=subprocess.DEVNULL)
    return load_exr(os.path.join(out, "frame000000.exr"))


def mask_backfacing_emission():
    """Multiplies every emissive material's emission strength by (1 - Backfacing)."""
    masked = 0
    for mat in bpy.data.materials:
        if not mat.use_nodes:
            continue
        nodes, links = mat.node_tree.nodes, mat.node_tree.links
        for n in list(nodes):
            if n.type != "BSDF_PRINCIPLED":
                continue
            strength = n.inputs["Emission Strength"]
            colour = n.inputs["Emission Color"]
            if strength.is_linked or strength.default_value == 0.0:
                continue
            if not colour.is_linked and sum(colour.default_value[:3]) == 0.0:
                continue
            geo = nodes.new("ShaderNodeNewGeometry")
            inv = nodes.new("ShaderNodeMath")
            inv.operation = "SUBTRACT"
            inv.inputs[0].default_value = 1.0
            links.new(geo.outputs["Backfacing"], inv.inputs[1])
            mul = nodes.new("ShaderNodeMath")
            mul.operation = "MULTIPLY"
            mul.inputs[1].default_value = strength.default_value
            links.new(inv.outputs[0], mul.inputs[0])
            links.new(mul.outputs[0], strength)
            masked += 1
    return masked


def cycles_render(scene, a, path):
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = a.spp
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.max_bounces = a.max_depth
    c.diffuse_bounces = a.max_depth
    c.glossy_bounces = a.max_depth
    c.transmission_bounces = a.max_depth
    c.transparent_max_bounces = a.max_depth
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.pixel_filter_type = "BOX"
    c.filter_width = 1.0
    c.seed = 1
    scene.world = bpy.data.worlds.new("black") if scene.world is None else scene.world
    scene.world.use_nodes = True
    bg = scene.world.node_tree.nodes.get("Background")
    if bg is not None:
        bg.inputs["Strength"].default_value = 0.0
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.image_settings.exr_codec = "ZIP"
    scene.render.filepath = os.path.abspath(path)
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    t = time.time()
    bpy.ops.render.render(write_still=True)
    return load_exr(path), time.time() - t


def object_ids(scene, cam, w, h, name_to_id):
    """Per pixel, the object id Blender's ray cast through the pixel centre hits (-1: none)."""
    dg = bpy.context.evaluated_depsgraph_get()
    frame = [cam.matrix_world @ v for v in cam.data.view_frame(scene=scene)]
    # view_frame: top-right, bottom-right, bottom-left, top-left.
    tr, br, bl, tl = frame
    origin = cam.matrix_world.translation
    ids = np.full((h, w), -1, dtype=np.int64)
    for y in range(h):
        fy = (y + 0.5) / h
        left = tl + (bl - tl) * fy
        right = tr + (br - tr) * fy
        for x in range(w):
            p = left + (right - left) * ((x + 0.5) / w)
            hit, _loc, _n, face, obj, _m = scene.ray_cast(dg, origin, (p - origin).normalized())
            if hit and obj.type == "MESH":
                mi = obj.data.polygons[face].material_index
                mat = obj.material_slots[mi].material if mi < len(obj.material_slots) else None
                ids[y, x] = name_to_id.get(mat.name if mat else "", -1)
    return ids


def interior(ids):
    """Pixels whose four neighbours see the same object."""
    m = ids >= 0
    inner = m.copy()
    inner[1:, :] &= ids[1:, :] == ids[:-1, :]
    inner[:-1, :] &= ids[:-1, :] == ids[1:, :]
    inner[:, 1:] &= ids[:, 1:] == ids[:, :-1]
    inner[:, :-1] &= ids[:, :-1] == ids[:, 1:]
    inner[0, :] = inner[-1, :] = False
    inner[:, 0] = inner[:, -1] = False
    return inner


def main():
    a = parse_args()
    doc = json.load(open(os.path.join(a.run, "materials.json")))
    view = doc.get("view")
    failures = []

    def check(ok, what):
        print(("ok   " if ok else "FAIL ") + what)
        if not ok:
            failures.append(what)

    glb = os.path.join(a.run, "materials.glb")
    if a.strip:
        os.makedirs(a.work, exist_ok=True)
        stripped = os.path.join(a.work, f"stripped_{a.strip}.glb")
        stripped_copy(glb, stripped, a.strip)
        glb = stripped
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=os.path.abspath(glb))
    scene = bpy.context.scene
    print(f"Blender {bpy.app.version_string}: {glb}")
    cams = [o for o in scene.objects if o.type == "CAMERA"]
    check(bool(cams), f"the capture's camera is imported ({len(cams)} cameras: {[c.name for c in cams]})")
    active_by_importer = scene.camera is not None and scene.camera in cams
    print(f"     the importer {'made' if active_by_importer else 'did not make'} it the scene camera")
    if not cams or not view:
        print("no camera: the remaining checks need it")
        sys.exit(1)
    cam = next((c for c in cams if c.name.startswith("capture view")), cams[0])
    scene.camera = cam

    # Upright: the floor's normal in Blender's world.
    objects = {o["id"]: o for o in doc["objects"]}
    name_to_id = {(o.get("name") or f"object {o['id']}"): o["id"] for o in doc["objects"]}
    floor_name = objects.get(a.floor_object, {}).get("name") or f"object {a.floor_object}"
    n = Vector((0.0, 0.0, 0.0))
    for o in scene.objects:
        if o.type != "MESH":
            continue
        slots = [s.material.name if s.material else "" for s in o.material_slots]
        rot = o.matrix_world.to_3x3()
        for poly in o.data.polygons:
            if poly.material_index < len(slots) and slots[poly.material_index] == floor_name:
                n += (rot @ poly.normal) * poly.area
    tilt = math.degrees(n.angle(Vector((0, 0, 1)))) if n.length > 0 else float("nan")
    check(tilt < 2.0, f"the floor ({floor_name}) faces Blender's +Z (tilt {tilt:.2f} degrees)")

    if a.no_render:
        if failures:
            print(f"{len(failures)} check(s) failed")
            sys.exit(1)
        print("import, camera and floor checks passed (no renders)")
        return
    k = view["intrinsics"]
    w, h = int(k["width"]), int(k["height"])
    scene.render.resolution_x, scene.render.resolution_y = w, h
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
    ids = object_ids(scene, cam, w, h, name_to_id)
    inner = interior(ids)
    ours = matfusion_render(a, view, w, h)
    two_sided, t2 = cycles_render(scene, a, os.path.join(a.work, "cycles_two_sided.exr"))
    masked = mask_backfacing_emission()
    front, t1 = cycles_render(scene, a, os.path.join(a.work, "cycles_front.exr"))
    renders = {"two_sided": two_sided, "front": front}
    print(f"     Cycles {w}x{h} at {a.spp} spp: {t2:.1f} s and {t1:.1f} s; {masked} emitter(s) masked")

    rows = []
    for oid in sorted(set(ids[inner].tolist())):
        sel = inner & (ids == oid)
        cnt = int(sel.sum())
        o = objects.get(oid, {})
        kind = "emitter" if o.get("emitter") else ("lambertian" if o.get("diffuse_only", True) else "glossy")
        mine = ours[sel].mean(axis=0)
        row = {"id": oid, "name": o.get("name") or f"object {oid}", "kind": kind, "pixels": cnt,
               "matfusion": mine.tolist()}
        for tag, img in renders.items():
            theirs = img[sel].mean(axis=0)
            row[tag] = theirs.tolist()
            row[f"{tag}_rel"] = float(lum(theirs) / lum(mine) - 1.0) if lum(mine) > 0 else float("nan")
        rows.append(row)
    print(f"{'object':>16} {'kind':>10} {'pixels':>6} {'front-only':>10} {'two-sided':>10}  (Cycles / matfusion - 1, luminance)")
    for r in rows:
        print(f"{r['name'][:16]:>16} {r['kind']:>10} {r['pixels']:6d} {r['front_rel']:+10.2%} {r['two_sided_rel']:+10.2%}")
    judged = [r for r in rows if r["kind"] == "lambertian" and r["pixels"] >= a.min_pixels]
    worst = max((abs(r["front_rel"]) for r in judged), default=float("nan"))
    check(bool(judged) and worst <= a.tolerance,
          f"{len(judged)} Lambertian objects within {a.tolerance:.0%} of matfusion render (front-only emission; worst {worst:.2%})")
    json.dump({"blender": bpy.app.version_string, "spp": a.spp, "width": w, "height": h,
               "importer_set_scene_camera": active_by_importer, "floor_tilt_deg": tilt,
               "objects": rows}, open(os.path.join(a.work, "blender_check.json"), "w"), indent=1)
    if failures:
        print(f"{len(failures)} check(s) failed")
        sys.exit(1)
    print("all Blender checks passed")


if __name__ == "__main__":
    # bpy 4.2 crashes in its interpreter shutdown after an import (signal 11 whatever the
    # outcome): leave with the checks' status without running it, removing the temporary
    # folder that the shutdown would have removed (/tmp/blender_XXXXXX).
    code = 0
    try:
        main()
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    except Exception:
        import traceback
        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    shutil.rmtree(bpy.app.tempdir, ignore_errors=True)
    os._exit(code)
