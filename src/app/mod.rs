//! The commands of `matfusion` as library functions: each takes its inputs as values (paths,
//! options), reports progress through callbacks, and returns what it did as data. No
//! argument parsing, no printing, no progress bars: the command line (`src/cli/`) parses,
//! calls these and shows the results; tests call them directly.
//!
//! - [`replay`]: a recorded sequence through the pipeline;
//! - [`protocol`]: the source paper's evaluation protocol (`evaluate`);
//! - [`report`]: the evaluation report of test renders against references (`eval`);
//! - [`render`]: novel views and relighting with published materials (`render`,
//!   `render-scene`);
//! - [`views`]: held-out views and renders of an estimate from them (shared);
//! - [`export`]: exports from published files (`export`, `export-scene`);
//! - [`inspect`]: what a sequence folder holds (`inspect`);
//! - [`bench`](mod@bench): the budget sweep and the scale runs (`bench`).

pub mod batch;
pub mod bench;
pub mod export;
pub mod inspect;
pub mod ldr;
pub mod plot;
pub mod protocol;
pub mod render;
pub mod replay;
pub mod report;
pub mod resample;
pub mod views;
