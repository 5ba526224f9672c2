//! What the reports' plots share: the bundled font and the error of a failed drawing.

use std::path::Path;

use crate::{Error, Result};

/// The bundled font (DejaVu Sans Mono, Bitstream Vera licence, `assets/fonts/`).
static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSansMono.ttf");

/// Registers the bundled font with plotters (once).
pub fn register_font() -> Result<()> {
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *ONCE
        .get_or_init(|| plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(Error::Invalid("the bundled font could not be loaded".into()))
    }
}

pub fn plot_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Image {
        path: path.to_path_buf(),
        reason: format!("cannot draw: {e}"),
    }
}
