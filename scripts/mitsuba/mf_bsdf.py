"""matfusion's BRDF as a Mitsuba 3 Python BSDF plugin ("matfusion_brdf").

    f(wi, wo) = albedo / pi + D(h) G2(wi, wo) F(wo.h) / (4 |n.wi| |n.wo|)

  alpha = max(roughness^2, 1e-4)
  D     = alpha^2 / (pi ((n.h)^2 (alpha^2 - 1) + 1)^2)                 (GGX)
  G2    = 1 / (1 + Lambda(wo) + Lambda(wi))       (height-correlated Smith)
  Lambda(w) = (-1 + sqrt(1 + alpha^2 tan^2 theta_w)) / 2
  F     = F0 + (1 - F0) (1 - wo.h)^5,   F0 = 0.08 * specular      (Schlick)

The specular lobe is achromatic (F0 is a scalar). The plugin is front-side
only; the scene wraps it in Mitsuba's `twosided`, which mirrors back-side
queries to the front, so the material is two-sided as in matfusion.

Sampling: a mixture of GGX half-vector sampling (pdf_h = D (n.h)) with
probability `p_spec` and cosine-weighted hemisphere sampling otherwise;
`pdf` returns the exact mixture density, so BSDF sampling and MIS in the
`path` integrator stay consistent. Requires a JIT variant (llvm_*).
"""
import drjit as dr
import mitsuba as mi

ALPHA_MIN = 1e-4


def alpha_from_roughness(roughness):
    return max(float(roughness) ** 2, ALPHA_MIN)


class MatfusionBRDF(mi.BSDF):
    def __init__(self, props):
        mi.BSDF.__init__(self, props)
        self.albedo = mi.Color3f(props["albedo_r"], props["albedo_g"], props["albedo_b"])
        self.alpha = alpha_from_roughness(props["roughness"])
        self.f0 = 0.08 * float(props["specular"])
        mean_albedo = (props["albedo_r"] + props["albedo_g"] + props["albedo_b"]) / 3.0
        # lobe selection probability: a heuristic, any value in (0,1) is unbiased
        p = (self.f0 + 0.1) / (self.f0 + 0.1 + mean_albedo)
        self.p_spec = min(max(p, 0.2), 0.8)
        glossy = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide
        diffuse = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
        self.m_components = [glossy, diffuse]
        self.m_flags = glossy | diffuse

    # -- model -------------------------------------------------------------
    def _lambda(self, cos_t):
        a2 = self.alpha * self.alpha
        c2 = cos_t * cos_t
        tan2 = dr.maximum(1.0 - c2, 0.0) / dr.maximum(c2, 1e-12)
        return 0.5 * (-1.0 + dr.sqrt(1.0 + a2 * tan2))

    def _D(self, cos_h):
        a2 = self.alpha * self.alpha
        t = cos_h * cos_h * (a2 - 1.0) + 1.0
        return a2 / (dr.pi * t * t)

    def _lobes(self, ctx):
        g = ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 0)
        d = ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 1)
        return g, d

    def _eval_pdf(self, ctx, si, wo, active):
        wi = si.wi
        cos_i = mi.Frame3f.cos_theta(wi)
        cos_o = mi.Frame3f.cos_theta(wo)
        active = active & (cos_i > 0.0) & (cos_o > 0.0)
        h = dr.normalize(wi + wo)
        cos_h = mi.Frame3f.cos_theta(h)
        o_dot_h = dr.maximum(dr.dot(wo, h), 0.0)
        D = self._D(cos_h)
        G = 1.0 / (1.0 + self._lambda(cos_i) + self._lambda(cos_o))
        F = self.f0 + (1.0 - self.f0) * dr.power(1.0 - o_dot_h, 5.0)
        spec = D * G * F / (4.0 * cos_i * cos_o)
        g_on, d_on = self._lobes(ctx)
        value = mi.Color3f(0.0)
        pdf = mi.Float(0.0)
        ps = self.p_spec
        if g_on and d_on:
            value = self.albedo * dr.inv_pi + spec
            pdf = ps * D * cos_h / (4.0 * dr.maximum(o_dot_h, 1e-12)) + (1.0 - ps) * cos_o * dr.inv_pi
        elif g_on:
            value = mi.Color3f(spec)
            pdf = D * cos_h / (4.0 * dr.maximum(o_dot_h, 1e-12))
        elif d_on:
            value = self.albedo * dr.inv_pi
            pdf = cos_o * dr.inv_pi
        value = dr.select(active, value * cos_o, 0.0)   # Mitsuba's eval includes |cos theta_o|
        pdf = dr.select(active, pdf, 0.0)
        return value, pdf

    # -- Mitsuba interface ---------------------------------------------------
    def eval(self, ctx, si, wo, active=True):
        return self._eval_pdf(ctx, si, wo, active)[0]

    def pdf(self, ctx, si, wo, active=True):
        return self._eval_pdf(ctx, si, wo, active)[1]

    def eval_pdf(self, ctx, si, wo, active=True):
        return self._eval_pdf(ctx, si, wo, active)

    def sample(self, ctx, si, sample1, sample2, active=True):
        wi = si.wi
        cos_i = mi.Frame3f.cos_theta(wi)
        active = active & (cos_i > 0.0)
        g_on, d_on = self._lobes(ctx)
        if g_on and d_on:
            pick_spec = sample1 < self.p_spec
        elif g_on:
            pick_spec = mi.Bool(True)
        else:
            pick_spec = mi.Bool(False)
        # GGX half vector, pdf_h = D(h) cos(theta_h)
        a2 = self.alpha * self.alpha
        u = sample2
        phi = 2.0 * dr.pi * u.x
        uy = dr.minimum(u.y, 1.0 - 1e-7)
        tan2 = a2 * uy / (1.0 - uy)
        cos_t = dr.rsqrt(1.0 + tan2)
        sin_t = dr.safe_sqrt(1.0 - cos_t * cos_t)
        s, c = dr.sincos(phi)
        h = mi.Vector3f(sin_t * c, sin_t * s, cos_t)
        wo_spec = 2.0 * dr.dot(wi, h) * h - wi
        wo_diff = mi.warp.square_to_cosine_hemisphere(u)
        wo = dr.select(pick_spec, wo_spec, wo_diff)
        bs = dr.zeros(mi.BSDFSample3f)
        bs.wo = wo
        bs.eta = 1.0
        bs.sampled_component = dr.select(pick_spec, mi.UInt32(0), mi.UInt32(1))
        bs.sampled_type = dr.select(pick_spec, mi.UInt32(+mi.BSDFFlags.GlossyReflection),
                                    mi.UInt32(+mi.BSDFFlags.DiffuseReflection))
        value, pdf = self._eval_pdf(ctx, si, wo, active)
        bs.pdf = pdf
        active = active & (pdf > 0.0)
        weight = dr.select(active, value / dr.maximum(pdf, 1e-20), 0.0)
        return bs, weight

    def traverse(self, callback):
        pass

    def parameters_changed(self, keys):
        pass

    def to_string(self):
        return (f"MatfusionBRDF[albedo={self.albedo}, alpha={self.alpha}, "
                f"f0={self.f0}, p_spec={self.p_spec}]")


_registered = False


def register():
    global _registered
    if not _registered:
        mi.register_bsdf("matfusion_brdf", lambda props: MatfusionBRDF(props))
        _registered = True
