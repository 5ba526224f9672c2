//! TEMPORARY stub
use crate::{frame::HdrImage, Result};
/// stub
#[derive(Clone, Copy, Debug)]
pub enum ExrPrecision {
    /// half
    Half,
    /// float
    Float,
}
/// stub
pub fn write_exr(_p: &std::path::Path, _i: &HdrImage, _q: ExrPrecision) -> Result<()> {
    Ok(())
}
