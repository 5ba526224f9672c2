//! The integration tests, one test binary (each file a module): every integration test
//! binary is linked with the release profile's thin LTO, some 35 s each on this 2-core
//! machine, so 22 of them (and the binary's empty unit-test harness, now off) took about 13
//! minutes of CI to build (`Cargo.toml`: `autotests = false`).
//! Run one file's tests with `cargo test --release --test integration FILE::`.

mod common;
mod stress_support;

mod batch;
mod brdf_fit;
mod estimate_albedo;
mod eval_command;
mod evaluate_protocol;
mod exports_up;
mod flip_reference;
mod ldr;
mod live;
mod live_python_client;
mod online_vs_offline;
mod pathtracer;
mod pipeline;
mod ply;
mod render_estimate;
mod replay_accuracy;
mod sample;
mod scenes_accuracy;
mod sequences;
mod smooth_shading;
mod stress_brdf;
mod stress_estimator;
mod stress_geometry;
mod stress_radiance;
mod synth;
mod zoo;
