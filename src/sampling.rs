//! TEMPORARY stub
/// stub
pub fn mis_power(a: f32, b: f32) -> f32 {
    a * a / (a * a + b * b)
}
/// stub
pub fn sample_triangle(u1: f32, u2: f32) -> (f32, f32, f32) {
    let s = u1.sqrt();
    (1.0 - s, s * (1.0 - u2), s * u2)
}
