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
