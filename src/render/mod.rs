//! Rendering: the reference path tracer. To be written.
