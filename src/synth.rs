//! synth: to be written.
