//! TEMPORARY stub (replaced by the BRDF module).
use crate::Rgb;
/// stub
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DisneyBrdf {
    /// a
    pub albedo: Rgb,
    /// r
    pub roughness: f32,
    /// s
    pub specular: f32,
}
/// stub
pub struct BrdfSample {
    /// s
    pub wi: glam::Vec3,
    /// s
    pub pdf: f32,
    /// s
    pub weight: Rgb,
}
impl DisneyBrdf {
    /// stub
    pub fn eval(&self, n: glam::Vec3, _wo: glam::Vec3, wi: glam::Vec3) -> Rgb {
        if n.dot(wi) > 0.0 { self.albedo / std::f32::consts::PI } else { Rgb::ZERO }
    }
    /// stub
    pub fn pdf(&self, n: glam::Vec3, _wo: glam::Vec3, wi: glam::Vec3) -> f32 {
        n.dot(wi).max(0.0) / std::f32::consts::PI
    }
    /// stub
    pub fn sample(&self, n: glam::Vec3, _wo: glam::Vec3, u: [f32; 3]) -> Option<BrdfSample> {
        let r = u[1].sqrt();
        let phi = 2.0 * std::f32::consts::PI * u[2];
        let l = glam::Vec3::new(r * phi.cos(), r * phi.sin(), (1.0 - u[1]).max(0.0).sqrt());
        let (t1, t2) = n.any_orthonormal_pair();
        let wi = t1 * l.x + t2 * l.y + n * l.z;
        Some(BrdfSample { wi, pdf: l.z / std::f32::consts::PI, weight: self.albedo })
    }
}
