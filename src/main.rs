//! The `matfusion` command line.
fn main() -> anyhow::Result<()> {
    Ok(())
}
