//! Low-discrepancy sequences: the radical inverse (van der Corput; Halton points are radical
//! inverses in successive prime bases), the Cranley-Patterson rotation that randomises a
//! point set while keeping its stratification, and Roberts' R2 sequence.
//!
//! The irradiance operator draws its samples from rotated Halton points
//! ([`crate::estimate::irradiance`]), the BRDF fit its direction uniforms from shifted R2
//! points ([`crate::estimate::brdf_fit`]): any prefix of either is well stratified, so
//! samples can be added progressively.

/// Generators of the R2 sequence (Roberts 2018): `1 / g` and `1 / g^2`, with `g` the real
/// root of `x^3 = x + 1` (the plastic number, the golden ratio's 2-D generalisation).
pub const R2: [f32; 2] = [0.754_877_7, 0.569_840_3];

/// Radical inverse of `i` in base `b` (van der Corput): the digits of `i` in base `b`
/// mirrored about the radix point, in `[0, 1)`.
#[inline]
pub fn radical_inverse(mut i: u32, b: u32) -> f32 {
    let inv = 1.0 / b as f64;
    let mut f = inv;
    let mut r = 0.0f64;
    while i > 0 {
        r += (i % b) as f64 * f;
        i /= b;
        f *= inv;
    }
    r as f32
}

/// Cranley-Patterson rotation: `x + shift` modulo 1, kept below 1 (at most `1 - EPSILON`).
#[inline]
pub fn cranley_patterson(x: f32, shift: f32) -> f32 {
    let y = x + shift;
    let y = if y >= 1.0 { y - 1.0 } else { y };
    y.min(1.0 - f32::EPSILON)
}

/// Point `index` of the R2 sequence shifted by `shift` (modulo 1): `shift + index R2`.
/// The fractional parts can round to 1; callers clamp where they need `[0, 1)`.
#[inline]
pub fn r2(index: u32, shift: [f32; 2]) -> [f32; 2] {
    let t = index as f32;
    [(shift[0] + t * R2[0]).fract(), (shift[1] + t * R2[1]).fract()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halton_prefix_is_stratified() {
        let xs: Vec<f32> = (0..16).map(|j| radical_inverse(j, 2)).collect();
        let mut bins = [0; 16];
        for x in xs {
            bins[(x * 16.0) as usize] += 1;
        }
        assert!(bins.iter().all(|&b| b == 1));
        assert!((radical_inverse(1, 3) - 1.0 / 3.0).abs() < 1e-7);
    }

    #[test]
    fn r2_prefix_covers_the_square() {
        // Every cell of a 4 x 4 grid holds one of the first 16 points, give or take one.
        let mut bins = [0u32; 16];
        for i in 0..16 {
            let [x, y] = r2(i, [0.5, 0.5]);
            bins[(x * 4.0) as usize * 4 + (y * 4.0) as usize] += 1;
        }
        assert!(bins.iter().all(|&b| b <= 2), "{bins:?}");
        assert_eq!(r2(0, [0.25, 0.75]), [0.25, 0.75]);
    }
}
