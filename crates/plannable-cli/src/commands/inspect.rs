//! `plannable inspect DATASET`: what a LeRobot dataset (v2.0, v2.1 or v3.0, ours or
//! anyone's) holds, read through [`LeRobotDataset`].

use std::path::PathBuf;

use clap::Args;
use plannable_data::lerobot::{Dtype, LeRobotDataset, DEFAULT_FEATURE_NAMES};

use crate::exit::CliResult;

/// `plannable inspect`.
#[derive(Args)]
pub struct InspectArgs {
    /// The LeRobot dataset folder (the one holding meta/info.json).
    #[arg(value_name = "DATASET")]
    dataset: PathBuf,
}

/// Prints the version, fps, robot type, totals, every feature and the cameras.
pub fn run(args: InspectArgs) -> CliResult {
    let ds = LeRobotDataset::open(&args.dataset)?;
    let info = ds.info();
    println!("dataset          {}", args.dataset.display());
    println!("codebase version {}", ds.codebase_version());
    println!("fps              {}", ds.fps());
    println!(
        "robot type       {}",
        info.robot_type.as_deref().unwrap_or("(none)")
    );
    println!("episodes         {}", ds.episodes().len());
    println!("frames           {}", ds.total_frames());
    println!("tasks            {}", ds.tasks().len());
    println!(
        "features         ({} besides LeRobot's {})",
        info.features.len(),
        DEFAULT_FEATURE_NAMES.join(", ")
    );
    let width = info
        .features
        .iter()
        .map(|f| f.name.len())
        .max()
        .unwrap_or(0);
    for f in &info.features {
        let names = match &f.names {
            Some(names) => format!("  [{}]", names.join(", ")),
            None => String::new(),
        };
        println!(
            "  {:<width$}  {:<7}  {:?}{names}",
            f.name,
            f.dtype.to_string(),
            f.shape
        );
    }
    let cameras = ds.cameras();
    println!("cameras          {}", cameras.len());
    for camera in cameras {
        let detail = match camera.dtype {
            Dtype::Video => {
                let v = ds.video_info(&camera.name).unwrap_or_default();
                let size = match (v.width, v.height) {
                    (Some(w), Some(h)) => format!("{w}x{h}"),
                    _ => format!("{:?}", camera.shape),
                };
                format!(
                    "video  codec {}  pix_fmt {}  {size}",
                    v.codec.as_deref().unwrap_or("?"),
                    v.pix_fmt.as_deref().unwrap_or("?")
                )
            }
            _ => format!("image (PNG/JPEG in parquet)  {:?}", camera.shape),
        };
        println!("  {:<width$}  {detail}", camera.name);
    }
    Ok(())
}
