//! The `matfusion` command line: arguments in ([`cli::args`]), the library's commands called
//! ([`matfusion::app`]), results shown; the edge of the program, where errors become messages.

mod cli;

fn main() -> anyhow::Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info")).init();
    cli::run()
}
