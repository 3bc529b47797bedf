//! `afmfit profile`: prints the analysis profile (TOML) that the given
//! flags make, for `--profile FILE`.

use super::args::{pipeline_options, PipelineArgs};
use afmfit::models::ModelKind;
use anyhow::{Context, Result};

/// Runs `afmfit profile`.
pub fn run(args: &PipelineArgs) -> Result<()> {
    let opts = pipeline_options(args, &[ModelKind::Kvm])?;
    print!(
        "{}",
        toml::to_string(&opts).context("writing the profile as TOML")?
    );
    Ok(())
}
