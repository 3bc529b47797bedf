//! `afmfit synth`: seeded synthetic KVM curves with known parameters,
//! written as CSV files that `afmfit fit` reads.

use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct SynthArgs {
    /// Output directory.
    #[arg(long, default_value = "synth")]
    dir: PathBuf,
    /// Number of curves.
    #[arg(long, short = 'n', default_value_t = 10)]
    count: u64,
    /// First seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Runs `afmfit synth`.
pub fn run(a: SynthArgs) -> Result<()> {
    std::fs::create_dir_all(&a.dir).with_context(|| format!("creating {}", a.dir.display()))?;
    for i in 0..a.count {
        let seed = a.seed + i;
        let params = afmfit::synth::SynthParams::varied(seed);
        let curve = afmfit::synth::synthesize(&params, seed);
        let path = a.dir.join(format!("synth_{seed:03}.csv"));
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        afmfit::synth::write_csv(&mut f, &params, &curve)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("{}", path.display());
    }
    Ok(())
}
