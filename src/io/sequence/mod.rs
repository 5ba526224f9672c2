//! Sequence readers: one [`crate::frame::Frame`] type out of every dataset layout. To be written.
