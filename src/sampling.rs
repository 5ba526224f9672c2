//! sampling: to be written.
