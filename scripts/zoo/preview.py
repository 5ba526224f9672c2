#!/usr/bin/env python3
"""Contact sheet of a rendered zoo scene (walk frames, held-out views, their diffuse-only
versions), tone-mapped for a person to look at: preview.py SCENE [--out sheet.png] [--every N].
Exposure: the 90th percentile of the first frame maps to 0.8, then sRGB."""
import argparse
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import zoo_render  # noqa: E402


def load(path):
    return np.array(zoo_render.mi.Bitmap(path), dtype=np.float32)[..., :3]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("--out")
    ap.add_argument("--every", type=int, default=4)
    ap.add_argument("--cols", type=int, default=6)
    a = ap.parse_args()
    zoo_render.setup()
    mi = zoo_render.mi
    paths = []
    res = os.path.join(a.scene, "results")
    frames = sorted(f for f in os.listdir(res) if f.startswith("frame"))
    paths += [os.path.join(res, f) for f in frames[::a.every]]
    for sub in ("holdout", "holdout_diffuse"):
        d = os.path.join(a.scene, sub, "results")
        if os.path.isdir(d):
            paths += [os.path.join(d, f) for f in sorted(os.listdir(d)) if f.startswith("frame")]
    imgs = [load(p) for p in paths]
    scale = 0.8 / max(1e-6, np.percentile(imgs[0].mean(-1), 90))
    h, w = imgs[0].shape[:2]
    rows = (len(imgs) + a.cols - 1) // a.cols
    sheet = np.zeros((rows * (h + 2), a.cols * (w + 2), 3), np.float32)
    for k, im in enumerate(imgs):
        r, c = divmod(k, a.cols)
        sheet[r * (h + 2):r * (h + 2) + h, c * (w + 2):c * (w + 2) + w] = im * scale
    x = np.clip(sheet, 0, 1)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    out = a.out or os.path.join(a.scene, "preview.png")
    mi.Bitmap((srgb * 255 + 0.5).astype(np.uint8), pixel_format=mi.Bitmap.PixelFormat.RGB).write(out)
    print(out)


if __name__ == "__main__":
    main()
