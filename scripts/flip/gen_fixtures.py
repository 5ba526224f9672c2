#!/usr/bin/env python3
"""Regenerates tests/fixtures/flip: small image pairs and what the reference NVIDIA FLIP
(flip-evaluator 1.7, see requirements.txt) says about them.

Deterministic (fixed numpy seed). Writes, in tests/fixtures/flip/:
  <image>.f32     linear RGB, H x W x 3 little-endian float32, row-major, origin top-left
  <fixture>_map.f32  the reference's per-pixel FLIP map, H x W little-endian float32
  manifest.json   per fixture: mode, the files, the reference's mean, the parameters it
                  returned (ppd, exposure start/stop/count) and how it was called.

Every input is stored as *linear* RGB. LDR fixtures call the reference with
inputsRGB=False (it then takes the floats as linear, as matfusion's ldr_flip does), except
`ldr_noise_srgb`, which passes the sRGB-encoded images with the reference's default
inputsRGB=True: the same numbers must come out.

Usage: bash scripts/flip/install.sh && .venv/bin/python scripts/flip/gen_fixtures.py
"""

import json
import os
import sys

import numpy as np
import flip_evaluator as fe

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "..", "tests", "fixtures", "flip")
W, H = 96, 64
TINY_W, TINY_H = 7, 5
SEED = 20261207


def srgb_encode(c):
    """Linear -> sRGB with the reference's piecewise formula (float32)."""
    c = c.astype(np.float32)
    return np.where(c <= 0.0031308, c * np.float32(12.92),
                    np.float32(1.055) * np.power(c, np.float32(1.0 / 2.4)) - np.float32(0.055)).astype(np.float32)


def blur3(img):
    """3x3 binomial blur with edge replication."""
    p = np.pad(img, ((1, 1), (1, 1), (0, 0)), mode="edge")
    k = np.array([1.0, 2.0, 1.0]) / 4.0
    tmp = sum(k[i] * p[:, i:i + W, :] for i in range(3))
    return sum(k[i] * tmp[i:i + H, :, :] for i in range(3)).astype(np.float32)


def ldr_reference(rng):
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    img = np.zeros((H, W, 3), np.float32)
    img[..., 0] = 0.15 + 0.7 * x / (W - 1)
    img[..., 1] = 0.2 + 0.6 * y / (H - 1)
    img[..., 2] = 0.5 + 0.3 * np.sin(x / 7.0) * np.cos(y / 5.0)
    # A checkerboard patch (edges), a disc (smooth colour) and fine texture.
    checker = ((x // 4 + y // 4) % 2 == 0) & (x >= 8) & (x < 40) & (y >= 8) & (y < 32)
    img[checker] = [0.9, 0.85, 0.8]
    img[~checker & (x >= 8) & (x < 40) & (y >= 8) & (y < 32)] = [0.05, 0.05, 0.08]
    disc = (x - 68) ** 2 + (y - 40) ** 2 < 14 ** 2
    img[disc] = [0.8, 0.2, 0.1]
    tex = (y >= 44) & (x < 40)
    img[tex] = rng.uniform(0.1, 0.6, size=(int(tex.sum()), 3))
    img[30, 50:90] = [1.0, 1.0, 1.0]  # a thin bright line
    return np.clip(img, 0.0, 1.0).astype(np.float32)


def hdr_reference(rng):
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    img = np.zeros((H, W, 3), np.float32)
    # A dim room: walls from 0.05 to about 1.5, a textured floor, a specular highlight
    # (about 50) and a small lamp (up to 1000).
    img[..., 0] = 0.05 + 1.2 * (x / (W - 1)) ** 2
    img[..., 1] = 0.06 + 0.9 * (y / (H - 1))
    img[..., 2] = 0.08 + 0.5 * (1.0 - x / (W - 1))
    floor = y >= 40
    img[floor] *= rng.uniform(0.5, 1.5, size=(int(floor.sum()), 1)).astype(np.float32)
    hl = (x - 30) ** 2 + (y - 50) ** 2 < 4 ** 2
    img[hl] = [50.0, 45.0, 40.0]
    lamp = (np.abs(x - 70) <= 1) & (np.abs(y - 10) <= 1)
    img[lamp] = [1000.0, 900.0, 700.0]
    img[(np.abs(x - 70) <= 3) & (np.abs(y - 10) <= 3) & ~lamp] = [120.0, 100.0, 80.0]
    return img.astype(np.float32)


def main():
    rng = np.random.default_rng(SEED)
    os.makedirs(OUT, exist_ok=True)
    images = {}

    ldr_ref = ldr_reference(rng)
    images["ldr_ref"] = ldr_ref
    images["ldr_noise"] = np.clip(ldr_ref + rng.normal(0.0, 0.05, ldr_ref.shape), 0.0, 1.0).astype(np.float32)
    images["ldr_blur"] = blur3(ldr_ref)
    images["ldr_color_shift"] = np.clip(ldr_ref * np.array([1.08, 0.93, 1.0]) + np.array([0.0, 0.02, -0.03]),
                                        0.0, 1.0).astype(np.float32)

    hdr_ref = hdr_reference(rng)
    images["hdr_ref"] = hdr_ref
    lamp_test = hdr_ref.copy()
    lamp_test[:, 1:] = hdr_ref[:, :-1]  # everything shifted one pixel right...
    lamp_test[:, 0] = hdr_ref[:, 0]
    lamp_test[:32] = hdr_ref[:32]  # ...but only below the lamp's rows: the highlight moves
    lamp_test[9:12, 69:72] *= 0.5  # and the lamp's core is half as bright
    images["hdr_highlights"] = lamp_test.astype(np.float32)
    noise = rng.normal(0.0, 1.0, hdr_ref.shape).astype(np.float32)
    images["hdr_noise"] = np.maximum(hdr_ref * (1.0 + 0.15 * noise) + 0.01 * noise, 0.0).astype(np.float32)
    images["hdr_gain"] = (hdr_ref * np.float32(1.4)).astype(np.float32)

    # Images smaller than the filters (radius 10 and 9 pixels at the default ppd): every
    # tap is clamped at a border, several times over.
    images["tiny_ldr_ref"] = rng.uniform(0.0, 1.0, (TINY_H, TINY_W, 3)).astype(np.float32)
    images["tiny_ldr_test"] = np.clip(images["tiny_ldr_ref"] + rng.normal(0.0, 0.1, (TINY_H, TINY_W, 3)),
                                      0.0, 1.0).astype(np.float32)
    images["tiny_hdr_ref"] = (rng.uniform(0.0, 3.0, (TINY_H, TINY_W, 3)) ** 2).astype(np.float32)
    images["tiny_hdr_ref"][2, 3] = [400.0, 380.0, 300.0]
    images["tiny_hdr_test"] = (images["tiny_hdr_ref"] * rng.uniform(0.7, 1.3, (TINY_H, TINY_W, 1))).astype(np.float32)

    # (name, mode, reference image, test image, evaluate kwargs, parameters)
    fixtures = [
        ("ldr_noise", "LDR", "ldr_ref", "ldr_noise", {"inputsRGB": False}, {}),
        ("ldr_blur", "LDR", "ldr_ref", "ldr_blur", {"inputsRGB": False}, {}),
        ("ldr_color_shift", "LDR", "ldr_ref", "ldr_color_shift", {"inputsRGB": False}, {}),
        ("ldr_identical", "LDR", "ldr_ref", "ldr_ref", {"inputsRGB": False}, {}),
        ("ldr_noise_srgb", "LDR", "ldr_ref", "ldr_noise", {"inputsRGB": True}, {}),
        ("ldr_noise_ppd40", "LDR", "ldr_ref", "ldr_noise", {"inputsRGB": False}, {"ppd": 40.0}),
        ("hdr_highlights", "HDR", "hdr_ref", "hdr_highlights", {}, {}),
        ("hdr_noise", "HDR", "hdr_ref", "hdr_noise", {}, {}),
        ("hdr_gain", "HDR", "hdr_ref", "hdr_gain", {}, {}),
        ("hdr_noise_fixed_exposures", "HDR", "hdr_ref", "hdr_noise", {},
         {"startExposure": -3.0, "stopExposure": 2.5, "numExposures": 4}),
        ("tiny_ldr", "LDR", "tiny_ldr_ref", "tiny_ldr_test", {"inputsRGB": False}, {}),
        ("tiny_hdr", "HDR", "tiny_hdr_ref", "tiny_hdr_test", {}, {}),
    ]

    for name, img in images.items():
        assert img.dtype == np.float32 and img.ndim == 3 and img.shape[2] == 3 and np.isfinite(img).all()
        img.astype("<f4").tofile(os.path.join(OUT, name + ".f32"))

    manifest = {
        "generator": "scripts/flip/gen_fixtures.py",
        "reference": "flip-evaluator " + fe_version(),
        "layout": "little-endian float32, row-major, origin top-left; images H x W x 3 linear RGB, maps H x W",
        "fixtures": [],
    }
    for name, mode, ref_name, test_name, kwargs, params in fixtures:
        ref = images[ref_name]
        test = images[test_name]
        if kwargs.get("inputsRGB", False):
            ref, test = srgb_encode(ref), srgb_encode(test)
        err, mean, used = fe.evaluate(np.ascontiguousarray(ref), np.ascontiguousarray(test), mode,
                                      applyMagma=False, parameters=dict(params), **kwargs)
        h, w = ref.shape[:2]
        err = np.asarray(err, np.float32).reshape(h, w)
        err.astype("<f4").tofile(os.path.join(OUT, name + "_map.f32"))
        entry = {
            "name": name,
            "mode": mode,
            "width": w,
            "height": h,
            "reference": ref_name + ".f32",
            "test": test_name + ".f32",
            "map": name + "_map.f32",
            "srgb_encoded_input": bool(kwargs.get("inputsRGB", False)),
            "parameters_in": params,
            "mean": float(mean),
            "ppd": float(used["ppd"]),
        }
        if mode == "HDR":
            entry["start_exposure"] = float(used["startExposure"])
            entry["stop_exposure"] = float(used["stopExposure"])
            entry["num_exposures"] = int(used["numExposures"])
        manifest["fixtures"].append(entry)
        print(f"{name:28s} mean {mean:.6f} max {err.max():.4f}"
              + (f" exposures {used['startExposure']:.3f}..{used['stopExposure']:.3f} x{used['numExposures']}"
                 if mode == "HDR" else ""))

    with open(os.path.join(OUT, "manifest.json"), "w") as f:
        json.dump(manifest, f, indent=1)
        f.write("\n")
    return 0


def fe_version():
    try:
        from importlib.metadata import version
        return version("flip-evaluator")
    except Exception:
        return "unknown"


if __name__ == "__main__":
    sys.exit(main())
