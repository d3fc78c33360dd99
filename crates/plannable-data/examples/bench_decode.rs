//! Frames per second of `LeRobotDataset::read_frames` over every episode and camera of a
//! dataset, repeated: `cargo run --release -p plannable-data --example bench_decode -- DATASET [REPEATS]`.
//! `scripts/fixtures/bench_decode_pyav.py` measures PyAV on the same files.

use plannable_data::lerobot::LeRobotDataset;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().ok_or("usage: bench_decode DATASET [REPEATS]")?;
    let repeats: usize = args.next().map_or(Ok(5), |r| r.parse())?;
    let ds = LeRobotDataset::open(&dir)?;
    let cameras: Vec<String> = ds.cameras().iter().map(|f| f.name.clone()).collect();
    // One warm-up pass (ffprobe results are cached per file, as in a real encode stage).
    for e in 0..ds.episodes().len() as u64 {
        for c in &cameras {
            ds.read_frames(e, c)?;
        }
    }
    let start = Instant::now();
    let mut frames = 0;
    for _ in 0..repeats {
        for e in 0..ds.episodes().len() as u64 {
            for c in &cameras {
                frames += ds.read_frames(e, c)?.len();
            }
        }
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "read_frames: {frames} frames in {secs:.3} s = {:.1} frames/s ({} calls, {:.1} ms/call)",
        frames as f64 / secs,
        repeats * ds.episodes().len() * cameras.len(),
        1e3 * secs / (repeats * ds.episodes().len() * cameras.len()) as f64
    );
    Ok(())
}
