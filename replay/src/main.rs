//! `afmfit-replay`: publishes recorded datasets over zenoh as an instrument
//! would. The zenoh transport arrives with the streaming issue; until then this
//! binary only lists what it would send, through the same readers as `afmfit fit`.

use anyhow::Result;
use clap::Parser;

/// Replays recorded AFM force curves (dry run for now: lists the curves).
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Files to replay (any format `afmfit fit` reads).
    paths: Vec<std::path::PathBuf>,
}

fn main() -> Result<()> {
    let args = Args::parse();
    for path in &args.paths {
        let curves = afmfit::formats::read_path(path, &afmfit::formats::ReadOptions::default())?;
        for curve in curves {
            let points: usize = curve.segments.iter().map(|s| s.len()).sum();
            println!(
                "{} curve {}: {} segments, {} points",
                path.display(),
                curve.index,
                curve.segments.len(),
                points
            );
        }
    }
    Ok(())
}
