//! `trainer plot`: figures of run folders.
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct PlotArgs {
    /// Run folders.
    pub runs: Vec<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "figures")]
    pub out: PathBuf,
}

pub fn run(_args: &PlotArgs) -> Result<()> {
    Ok(())
}
