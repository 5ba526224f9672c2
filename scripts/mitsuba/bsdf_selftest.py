#!/usr/bin/env python3
"""Self-test of the matfusion_brdf Mitsuba plugin (needs an llvm_* variant).

1. eval() equals an independent NumPy evaluation of matfusion's formula
   (including the back side through `twosided`);
2. eval_pdf() == (eval(), pdf());
3. pdf() integrates to 1 over the hemisphere (uniform-sphere Monte Carlo);
4. sample() is consistent: E[weight] over sample() == integral of eval()
   (the directional albedo), estimated independently by uniform sampling.
Exits non-zero on failure.
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mf_env import setup_variant  # noqa: E402

variant = setup_variant()
import drjit as dr  # noqa: E402
import mitsuba as mi  # noqa: E402
if not variant.startswith("llvm"):
    print(f"bsdf_selftest: variant {variant} is not a JIT variant; skipped")
    sys.exit(0)
import mf_bsdf  # noqa: E402

mf_bsdf.register()


def ref_brdf(albedo, rough, spec, wi, wo):
    """NumPy reference of matfusion's BRDF (local frame, n = +z)."""
    a = max(rough ** 2, 1e-4)
    a2 = a * a
    ci, co = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    ch = np.abs(h[:, 2])
    D = a2 / (np.pi * (ch ** 2 * (a2 - 1) + 1) ** 2)

    def lam(c):
        t2 = (1 - c * c) / (c * c)
        return (-1 + np.sqrt(1 + a2 * t2)) / 2
    G = 1 / (1 + lam(ci) + lam(co))
    f0 = 0.08 * spec
    F = f0 + (1 - f0) * (1 - np.abs((wo * h).sum(1))) ** 5
    s = D * G * F / (4 * ci * co)
    return np.asarray(albedo)[None, :] / np.pi + s[:, None]


def make(albedo, rough, spec):
    return mi.load_dict({"type": "twosided", "bsdf": {
        "type": "matfusion_brdf", "albedo_r": albedo[0], "albedo_g": albedo[1],
        "albedo_b": albedo[2], "roughness": rough, "specular": spec}})


def si_with(wi):
    si = dr.zeros(mi.SurfaceInteraction3f, wi.shape[0])
    si.wi = mi.Vector3f(wi[:, 0], wi[:, 1], wi[:, 2])
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    si.n = mi.Normal3f(0, 0, 1)
    return si


def to_np(v):
    return np.array(v).T if np.array(v).ndim == 2 else np.array(v)


def main():
    rng = np.random.default_rng(1)
    ok = True
    ctx = mi.BSDFContext()
    for albedo, rough, spec in [([0.15, 0.25, 0.65], 0.3, 0.5), ([0.7, 0.55, 0.15], 0.6, 1.0),
                                ([0.5, 0.5, 0.5], 0.45, 1.0), ([0.8, 0.2, 0.1], 1.0, 0.0)]:
        bsdf = make(albedo, rough, spec)
        # 1 + 2: eval vs reference on random directions, both sides
        n = 20000
        wi = rng.normal(size=(n, 3)); wi /= np.linalg.norm(wi, axis=1, keepdims=True)
        wo = rng.normal(size=(n, 3)); wo /= np.linalg.norm(wo, axis=1, keepdims=True)
        wo[:, 2] = np.abs(wo[:, 2]) * np.sign(wi[:, 2])          # same side: reflection
        keep = (np.abs(wi[:, 2]) > 0.02) & (np.abs(wo[:, 2]) > 0.02)
        wi, wo = wi[keep], wo[keep]
        si = si_with(wi)
        wo_mi = mi.Vector3f(wo[:, 0], wo[:, 1], wo[:, 2])
        val = to_np(bsdf.eval(ctx, si, wo_mi))
        pdf = np.array(bsdf.pdf(ctx, si, wo_mi))
        v2, p2 = bsdf.eval_pdf(ctx, si, wo_mi)
        ref = ref_brdf(albedo, rough, spec, wi, wo) * np.abs(wo[:, 2])[:, None]
        rel = np.max(np.abs(val - ref) / np.maximum(ref, 1e-3))
        same = np.allclose(to_np(v2), val, rtol=1e-6, atol=1e-7) and np.allclose(np.array(p2), pdf, rtol=1e-6)
        # 3: pdf normalisation for a few fixed wi (uniform sphere samples)
        m = 400000
        pnorm, alb_u, alb_s, frac = [], [], [], []
        for ct in (0.95, 0.6, 0.25):
            wi1 = np.tile([np.sqrt(1 - ct * ct), 0.0, ct], (m, 1))
            d = rng.normal(size=(m, 3)); d /= np.linalg.norm(d, axis=1, keepdims=True)
            d[:, 2] = np.abs(d[:, 2])
            si1 = si_with(wi1)
            dm = mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])
            pdf1 = np.array(bsdf.pdf(ctx, si1, dm))
            ev1 = to_np(bsdf.eval(ctx, si1, dm))
            pnorm.append(np.mean(pdf1) * 2 * np.pi)
            alb_u.append(np.mean(ev1, axis=0) * 2 * np.pi)
            s1 = mi.Float(rng.random(m).astype(np.float32))
            s2 = mi.Point2f(rng.random(m).astype(np.float32), rng.random(m).astype(np.float32))
            bs, w = bsdf.sample(ctx, si1, s1, s2)
            alb_s.append(np.mean(to_np(w), axis=0))
            # integral of pdf over the upper hemisphere == probability that sample() succeeds
            frac.append(np.mean((np.array(bs.pdf) > 0) & (np.array(bs.wo.z) > 0)))
        pn_ok = all(abs(p - f) < 0.01 for p, f in zip(pnorm, frac))
        al_ok = all(np.all(np.abs(a - b) <= 0.01 * np.maximum(a, 0.05)) for a, b in zip(alb_u, alb_s))
        good = rel < 1e-3 and same and pn_ok and al_ok
        ok &= good
        print(f"albedo={albedo} rough={rough} spec={spec}: max rel eval err {rel:.2e}, eval_pdf consistent {same}, "
              f"int pdf / P(sample ok) = {', '.join(f'{p:.4f}/{f:.4f}' for p, f in zip(pnorm, frac))}, "
              f"albedo uniform/sampled = {', '.join(f'{a.mean():.4f}/{b.mean():.4f}' for a, b in zip(alb_u, alb_s))}"
              f" -> {'OK' if good else 'FAIL'}")
    print("bsdf_selftest:", "PASS" if ok else "FAIL")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
