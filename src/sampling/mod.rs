//! Sampling routines and their densities, pbrt style.
//!
//! - This file: [`ShadingFrame`], the supplement's normal frame (eqs. 6-8) that local
//!   directions are expressed in (`z` along the shading normal), and [`mis_power`], the
//!   power heuristic of multiple importance sampling.
//! - `warps.rs` (re-exported here): warps from the unit square to directions and triangle
//!   points, each with its pdf and, where cheap, its inversion.
//! - [`lowdiscrepancy`]: radical inverse (Halton), Cranley-Patterson rotation, R2.
//! - [`chi2`]: the reusable chi-square goodness-of-fit harness that tests every direction
//!   sampler of the crate against its pdf (pbrt's `bsdfs_test.cpp`, Mitsuba's `chi2.py`).

// `!(x > 0.0)` is deliberate throughout: it is also true for NaN, which must fail too.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use glam::Vec3;

pub mod chi2;
pub mod lowdiscrepancy;
mod warps;

pub use warps::{
    cosine_hemisphere_pdf, ggx_d, ggx_d_sin_cos, invert_cosine_hemisphere_sample, invert_ggx_half_sample,
    invert_triangle_sample, sample_cosine_hemisphere, sample_ggx_half, sample_triangle, sample_uniform_hemisphere,
    sample_uniform_sphere, triangle_pdf, uniform_hemisphere_pdf, uniform_sphere_pdf,
};

/// An orthonormal, right-handed shading frame `(t1, t2, n)`: `t1 x t2 = n`.
///
/// Built as in the supplement's eqs. 6-8, so that directions sampled here agree
/// bit-for-bit with any other implementation of that construction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShadingFrame {
    /// First tangent, `t1 = t2 x n`.
    pub t1: Vec3,
    /// Second tangent (eq. 7).
    pub t2: Vec3,
    /// The shading normal (eq. 8: `t3 = n`), the local `z` axis.
    pub n: Vec3,
}

impl ShadingFrame {
    /// The frame of unit normal `n` (eqs. 6-8): `t2 = (-ny, nx, 0) / |.|` when
    /// `|nx| > |nz|`, else `(0, -nz, ny) / |.|`; `t1 = t2 x n`.
    ///
    /// `n` must be a unit vector. The branch keeps the vector that is normalised away
    /// from zero length: in the first branch its length is at least `|nx| > 0`; in the
    /// else branch `ny^2 + nz^2 = 0` would force `nx = 0` too, i.e. `n = 0`.
    #[inline]
    pub fn from_normal(n: Vec3) -> Self {
        let t2 = if n.x.abs() > n.z.abs() {
            Vec3::new(-n.y, n.x, 0.0)
        } else {
            Vec3::new(0.0, -n.z, n.y)
        }
        .normalize();
        let t1 = t2.cross(n);
        ShadingFrame { t1, t2, n }
    }

    /// Local coordinates `(x, y, z)` (z along the normal) to world space.
    #[inline]
    pub fn to_world(&self, local: Vec3) -> Vec3 {
        self.t1 * local.x + self.t2 * local.y + self.n * local.z
    }

    /// World space to local coordinates (z along the normal).
    #[inline]
    pub fn to_local(&self, world: Vec3) -> Vec3 {
        Vec3::new(world.dot(self.t1), world.dot(self.t2), world.dot(self.n))
    }
}

/// Veach's power heuristic with exponent 2, the MIS weight of a sample drawn from
/// strategy `a` when strategy `b` could also have drawn it (one sample each):
/// `pdf_a^2 / (pdf_a^2 + pdf_b^2)`.
///
/// Computed from the ratio, so huge pdfs (near-specular lobes) do not overflow; an
/// infinite `pdf_a` (a delta strategy) gives 1 and `pdf_a == 0` gives 0.
#[inline]
pub fn mis_power(pdf_a: f32, pdf_b: f32) -> f32 {
    if !(pdf_a > 0.0) {
        return 0.0;
    }
    if pdf_a.is_infinite() {
        return if pdf_b.is_infinite() { 0.5 } else { 1.0 };
    }
    let r = pdf_b / pdf_a;
    1.0 / (1.0 + r * r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Pcg32;

    fn normals() -> Vec<Vec3> {
        let mut v = vec![Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, -Vec3::Y, -Vec3::Z];
        v.push(Vec3::new(1.0, 1.0, 0.0).normalize());
        v.push(Vec3::new(1.0, 0.0, 1.0).normalize()); // |nx| == |nz|: the else branch
        v.push(Vec3::new(0.0, 1.0, 1e-7).normalize());
        v.push(Vec3::new(1e-7, 1.0, 0.0).normalize());
        let mut r = Pcg32::new(11, 0);
        for _ in 0..2000 {
            v.push(sample_uniform_sphere(r.next_f32(), r.next_f32()));
        }
        v
    }

    #[test]
    fn frame_is_orthonormal_and_right_handed() {
        for n in normals() {
            let f = ShadingFrame::from_normal(n);
            for (a, b) in [(f.t1, f.t2), (f.t1, f.n), (f.t2, f.n)] {
                assert!(a.dot(b).abs() < 1e-6, "{n}: {a} . {b}");
            }
            for t in [f.t1, f.t2, f.n] {
                assert!((t.length() - 1.0).abs() < 1e-6, "{n}");
            }
            assert!((f.t1.cross(f.t2) - f.n).length() < 1e-6, "{n}: not right-handed");
            let w = Vec3::new(0.3, -0.4, 0.866);
            assert!((f.to_local(f.to_world(w)) - w).length() < 1e-6);
            assert!((f.to_world(Vec3::Z) - n).length() < 1e-6);
        }
    }

    #[test]
    fn frame_follows_eq_7() {
        let n = Vec3::new(0.8, 0.6, 0.0);
        let f = ShadingFrame::from_normal(n);
        assert!((f.t2 - Vec3::new(-0.6, 0.8, 0.0)).length() < 1e-7);
        let f = ShadingFrame::from_normal(Vec3::Z);
        assert!((f.t2 - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-7);
        assert!((f.t1 - Vec3::new(-1.0, 0.0, 0.0)).length() < 1e-7);
    }

    #[test]
    fn power_heuristic() {
        assert!((mis_power(1.0, 1.0) - 0.5).abs() < 1e-7);
        assert!((mis_power(2.0, 1.0) - 0.8).abs() < 1e-7);
        assert!((mis_power(2.0, 1.0) + mis_power(1.0, 2.0) - 1.0).abs() < 1e-7);
        assert_eq!(mis_power(0.0, 1.0), 0.0);
        assert_eq!(mis_power(0.0, 0.0), 0.0);
        assert_eq!(mis_power(f32::INFINITY, 3.0), 1.0);
        assert!((mis_power(1e30, 1e30) - 0.5).abs() < 1e-7);
    }
}
