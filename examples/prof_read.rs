//! Times the readers alone: `prof_read PASSES FILE...` reads the files into
//! memory once, then parses all of them PASSES times on one thread and
//! prints the fastest and the median pass in ms and MB/s (for perf and for
//! comparing reader changes on a noisy machine).
use afmfit::formats::{read_bytes, ReadOptions};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let passes: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let files: Vec<(String, Vec<u8>)> = args[2..]
        .iter()
        .map(|p| (p.clone(), std::fs::read(p).expect("readable file")))
        .collect();
    let bytes: usize = files.iter().map(|f| f.1.len()).sum();
    let opts = ReadOptions::default();
    let mut times = Vec::with_capacity(passes);
    let mut points = 0usize;
    for _ in 0..passes.max(1) {
        let t = std::time::Instant::now();
        points = 0;
        for (name, b) in &files {
            let c = read_bytes(name, b, &opts).expect("parses");
            points += c[0].segments.iter().map(|s| s.len()).sum::<usize>();
        }
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let (best, median) = (times[0], times[times.len() / 2]);
    println!(
        "{} files, {:.2} MB, {points} points: best {:.3} ms ({:.0} MB/s), median {:.3} ms",
        files.len(),
        bytes as f64 / 1e6,
        best * 1e3,
        bytes as f64 / best / 1e6,
        median * 1e3,
    );
}
