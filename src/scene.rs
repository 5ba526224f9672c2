//! scene: to be written.
