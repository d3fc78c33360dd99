//! `plannable train --resume` through the binary: a run killed mid-way and
//! resumed ends with the same `model.safetensors` and log (but for each
//! epoch's `seconds`) as an uninterrupted one; a finished run resumed is a
//! no-op that says so; an occupied folder without `--resume`, and other
//! settings with it, are refused with one sentence and exit status 2.

mod common;

use common::{ok, refused, train_tiny_cmd};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use plannable_core::protocol::{BLOCK_DIM, STATE_DIM};
use plannable_data::latents::{split_episodes, EpisodeEntry, LatentCacheWriter, LatentEpisode};
use plannable_data::synthetic::synthetic_manifest;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const EPISODES: u64 = 30;
const STATES: usize = 24;
const DIM: usize = 8;

/// A pooled 8-d cache whose latents drift with the actions.
fn write_cache(dir: &Path) {
    let manifest = synthetic_manifest(1, DIM);
    let keys: Vec<(String, u64)> = (0..EPISODES).map(|e| ("reach".into(), e)).collect();
    let mut writer = LatentCacheWriter::open(dir, manifest).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for (e, split) in split_episodes(&keys).into_iter().enumerate() {
        let actions: Vec<f32> = (0..(STATES - 1) * BLOCK_DIM)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let mut z: Vec<f32> = (0..DIM).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut latents = z.clone();
        for block in actions.chunks(BLOCK_DIM) {
            z.iter_mut()
                .zip(block.iter().cycle())
                .for_each(|(v, a)| *v = 0.9 * *v + 0.3 * a);
            latents.extend_from_slice(&z);
        }
        let entry = EpisodeEntry {
            episode_index: e as u64,
            task: "reach".into(),
            mode: "random".into(),
            episode: e as u64,
            split,
            states: STATES,
            success: None,
        };
        let state = vec![0.0; STATES * STATE_DIM];
        writer
            .write(&LatentEpisode {
                entry,
                latents,
                actions,
                state,
            })
            .unwrap();
    }
    writer.finish().unwrap();
}

/// `plannable train` of the tiny predictor (`h_train` 2, one thread), plus `extra`.
fn train_cmd(cache: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut cmd = train_tiny_cmd(cache, out, &["--h-train", "2", "--threads", "1"]);
    cmd.args(extra);
    cmd
}

/// The log's lines without the wall-clock `seconds`.
fn log_without_seconds(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("train_log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v.as_object_mut().unwrap().remove("seconds");
            v
        })
        .collect()
}

#[test]
fn a_killed_run_resumes_to_the_same_bytes_and_a_finished_one_is_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let (cache, whole, parts) = (
        dir.path().join("cache"),
        dir.path().join("whole"),
        dir.path().join("parts"),
    );
    write_cache(&cache);
    let epochs = ["--epochs", "8"];
    ok(&mut train_cmd(&cache, &whole, &epochs));

    // Killed as soon as the first epoch's resume state is on disk.
    let mut child = train_cmd(&cache, &parts, &epochs)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while !parts.join("resume.safetensors").exists() {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no resume state"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let logged = log_without_seconds(&parts).len();
    assert!(logged < 8, "the run finished before it was killed");

    let message = refused(&mut train_cmd(&cache, &parts, &epochs));
    assert!(message.contains("pass --resume"), "{message}");
    let message = refused(&mut train_cmd(
        &cache,
        &parts,
        &["--epochs", "9", "--resume"],
    ));
    assert!(message.contains("settings.epochs = 8"), "{message}");

    let mut resume = epochs.to_vec();
    resume.push("--resume");
    let out = ok(&mut train_cmd(&cache, &parts, &resume));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("resumed after epoch"), "{stdout}");
    assert!(stdout.contains("no-motion baseline"), "{stdout}");
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    assert!(read(&whole, "model.safetensors") == read(&parts, "model.safetensors"));
    assert_eq!(log_without_seconds(&whole), log_without_seconds(&parts));
    assert!(parts.join("loss_curve.png").is_file());

    let log = read(&parts, "train_log.jsonl");
    let out = ok(&mut train_cmd(&cache, &parts, &resume));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("already finished"), "{stdout}");
    assert!(stdout.contains("nothing to do"), "{stdout}");
    assert!(read(&parts, "train_log.jsonl") == log);
}
