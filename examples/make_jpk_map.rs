//! Writes a synthetic JPK force map (`.jpk-force-map`) of seeded KVM
//! curves, for reader tests and benchmarks (see `afmfit::synth_jpk`).
//!
//! ```sh
//! cargo run --release --example make_jpk_map -- OUT.jpk-force-map --grid 256 --points 1000 [--seed N]
//! ```

use std::io::BufWriter;
use std::path::PathBuf;
use std::time::Instant;

use afmfit::synth_jpk::{write_map, MapSpec};
use anyhow::{Context, Result};
use clap::Parser;

/// Writes a synthetic JPK force map of seeded KVM curves.
#[derive(Parser, Debug)]
struct Args {
    /// Output file (`.jpk-force-map`).
    out: PathBuf,
    /// Grid size: `N` (N×N) or `COLSxROWS` (e.g. `3x2`).
    #[arg(long, default_value = "256")]
    grid: String,
    /// Samples per segment (approach and retract each).
    #[arg(long, default_value_t = 1000)]
    points: usize,
    /// Seed of the per-pixel parameters and noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn parse_grid(s: &str) -> Result<(u32, u32)> {
    let (a, b) = match s.split_once(['x', 'X']) {
        Some((a, b)) => (a, b),
        None => (s, s),
    };
    let n = |v: &str| {
        v.trim()
            .parse::<u32>()
            .with_context(|| format!("--grid {s:?}: expected N or COLSxROWS"))
    };
    Ok((n(a)?, n(b)?))
}

fn main() -> Result<()> {
    let args = Args::parse();
    let spec = MapSpec {
        grid: parse_grid(&args.grid)?,
        points: args.points,
        seed: args.seed,
        ..MapSpec::default()
    };
    let t0 = Instant::now();
    let file = std::fs::File::create(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let summary = write_map(&spec, BufWriter::with_capacity(1 << 20, file))?;
    let size = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    eprintln!(
        "{}: {}x{} curves of 2 x {} points, {} entries, {:.1} MB ({:.1} MB of channel data), {:.1} s",
        args.out.display(),
        spec.grid.0,
        spec.grid.1,
        spec.points,
        summary.entries,
        size as f64 / 1e6,
        summary.channel_bytes as f64 / 1e6,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
