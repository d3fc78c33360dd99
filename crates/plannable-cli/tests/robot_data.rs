//! The whole pipeline on real-robot-shaped data plannable did not collect:
//! the LeRobot-written Bridge fixtures of plannable-data (v3.0 and v2.1; 6
//! episodes, 8-d state, 7-d actions that are the next state's difference, no
//! success labels) through `encode` (the default `thumbnail` encoder, either
//! camera), `train` (episode 4 validating) and `range` with
//! `gaussian-matched` alternatives and seeded sweeps; and the refusal of a
//! checkpoint on a cache of another action shape (a Meta-World-shaped one).

mod common;

use common::{ok, plannable, refused, stderr};
use plannable_core::protocol::{ACTION_DIM, ENV_STEPS_PER_BLOCK, STATE_DIM};
use plannable_data::latents::{LatentCache, LatentCacheWriter, LatentEpisode};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::Instant;

const CAMERAS: [&str; 2] = ["observation.images.image_0", "observation.images.image_1"];

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../plannable-data/tests/fixtures")
        .join(name)
}

fn json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// `plannable encode` of `dataset` into `out` (default encoder), plus `extra`; it must succeed.
fn encode(dataset: &Path, out: &Path, extra: &[&str]) {
    ok(plannable()
        .arg("encode")
        .arg("--dataset")
        .arg(dataset)
        .arg("--out")
        .arg(out)
        .args(extra));
}

/// The default-size predictor, 2 epochs of H_train 2, on `cache` into `out`; it must succeed.
fn train(cache: &Path, out: &Path) -> String {
    let o = ok(plannable()
        .args(["train", "--epochs", "2", "--h-train", "2", "--threads", "1"])
        .arg("--latents")
        .arg(cache)
        .arg("--out")
        .arg(out));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// `plannable range` of `checkpoints` (comma-separated) on `cache` with 20
/// gaussian-matched alternatives per window, 3 episodes per sweep, seeds 0
/// and 1 (windows of 4 history states, lookaheads 1-3 and horizon 3 fit in
/// every episode, the shortest having 14 states).
fn range(cache: &Path, checkpoints: &str, out: &Path) -> std::process::Command {
    let mut cmd = plannable();
    cmd.args(["range", "--checkpoint", checkpoints])
        .arg("--cache")
        .arg(cache)
        .arg("--out")
        .arg(out)
        .args(["--alternatives", "gaussian-matched", "--candidates", "20"])
        .args(["--lookahead", "1,2,3", "--horizon", "3"])
        .args(["--episodes", "3", "--seeds", "0,1"]);
    cmd
}

/// The per-dimension stds each model's gaussian-matched alternatives were
/// drawn with, by model label.
fn action_stds(range: &Value) -> Vec<(String, Vec<f64>)> {
    let scales = range["action_scales"].as_array().unwrap();
    scales
        .iter()
        .map(|s| {
            let std = s["std"].as_array().unwrap();
            let std = std.iter().map(|v| v.as_f64().unwrap()).collect();
            (s["model"].as_str().unwrap().to_string(), std)
        })
        .collect()
}

/// encode -> train -> range on one fixture in `tmp` (`cache`, `model`,
/// `range`), checking what each wrote.
fn pipeline(name: &str, tmp: &Path) {
    let (cache, model, out) = (tmp.join("cache"), tmp.join("model"), tmp.join("range"));
    let start = Instant::now();
    encode(&fixture(name), &cache, &[]);
    let manifest = json(&cache.join("manifest.json"));
    assert_eq!(manifest["encoder"], "thumbnail", "{manifest}");
    assert_eq!(manifest["env_steps_per_state"], 1, "{manifest}");
    assert_eq!(manifest["action_dim"], 7, "{manifest}");
    assert_eq!(manifest["state_dim"], 8, "{manifest}");
    assert_eq!(manifest["success_labels"], false, "{manifest}");
    let preprocessing = manifest["preprocessing"].as_str().unwrap();
    assert!(preprocessing.starts_with(&format!("camera {}", CAMERAS[0])));
    let index = LatentCache::open(&cache).unwrap().index;
    let states: Vec<usize> = index.iter().map(|e| e.states).collect();
    assert_eq!(states, [16, 20, 14, 18, 15, 17], "one state per frame");
    let validation: Vec<u64> = index
        .iter()
        .filter(|e| e.split == plannable_data::latents::Split::Validation)
        .map(|e| e.episode_index)
        .collect();
    assert_eq!(validation, [4], "every fifth episode validates");
    let encoded = start.elapsed();

    let printed = train(&cache, &model);
    assert!(printed.contains("validation windows"), "{printed}");
    let trained = start.elapsed();

    let models = format!("{},random-init", model.display());
    ok(&mut range(&cache, &models, &out));
    let done = start.elapsed();
    eprintln!(
        "{name}: encode {:.1} s, train {:.1} s, range {:.1} s, total {:.1} s",
        encoded.as_secs_f64(),
        (trained - encoded).as_secs_f64(),
        (done - trained).as_secs_f64(),
        done.as_secs_f64()
    );

    let result = json(&out.join("range.json"));
    assert_eq!(result["demonstrations"], "all-no-success-filter");
    assert_eq!(result["config"]["alternatives"]["kind"], "gaussian-matched");
    // Both models draw from the training split's recorded actions: 7
    // non-zero stds each, the same for both (the same cache and split).
    let stds = action_stds(&result);
    let labels: Vec<&str> = stds.iter().map(|(label, _)| label.as_str()).collect();
    assert_eq!(
        labels,
        ["model", "random-init"],
        "{}",
        result["action_scales"]
    );
    for (label, std) in &stds {
        assert_eq!(
            std.len(),
            7,
            "{label}: one std per action dimension: {std:?}"
        );
        assert!(std.iter().all(|s| *s > 1e-4), "{label}: {std:?}");
    }
    assert_eq!(stds[0].1, stds[1].1);
    let sweeps = result["sweeps"].as_array().unwrap();
    assert_eq!(sweeps.len(), 2, "{sweeps:?}");
    for (sweep, seed) in sweeps.iter().zip([0, 1]) {
        assert_eq!(sweep["seed"], seed);
        let episodes = sweep["episodes"].as_array().unwrap();
        assert_eq!(episodes.len(), 3, "{sweep}");
        // Both models measured in each sweep, at every lookahead.
        let curves = sweep["curves"].as_array().unwrap();
        assert_eq!(curves.len(), 2, "{sweep}");
        for curve in curves {
            assert_eq!(curve["points"].as_array().unwrap().len(), 3, "{curve}");
        }
    }
    assert_eq!(result["curves"].as_array().unwrap().len(), 2);
    let md = std::fs::read_to_string(out.join("range.md")).unwrap();
    assert!(md.contains("no success filter was applied"), "{md}");
    assert!(md.contains("gaussian-matched"), "{md}");
}

/// The v3.0 fixture through the pipeline, then (on its cache and
/// checkpoint, to keep the test short) the camera choice and the refusal of
/// checkpoints on a cache of another action shape.
#[test]
fn the_v3_0_fixture_runs_through_encode_train_and_range() {
    let tmp = tempfile::tempdir().unwrap();
    pipeline("bridge-v30", tmp.path());
    encode_takes_either_camera_and_refuses_an_unknown_one_listing_them(tmp.path());
    a_checkpoint_is_refused_on_a_cache_of_another_action_shape(tmp.path());
}

#[test]
fn the_v2_1_fixture_runs_through_encode_train_and_range() {
    let tmp = tempfile::tempdir().unwrap();
    pipeline("bridge-v21", tmp.path());
}

/// `tmp/cache` holds the default camera's (image_0) encoding.
fn encode_takes_either_camera_and_refuses_an_unknown_one_listing_them(tmp: &Path) {
    let dataset = fixture("bridge-v30");
    let image_1 = tmp.join("image_1");
    encode(&dataset, &image_1, &["--camera", CAMERAS[1]]);
    let manifest = json(&image_1.join("manifest.json"));
    let preprocessing = manifest["preprocessing"].as_str().unwrap();
    assert!(
        preprocessing.starts_with(&format!("camera {};", CAMERAS[1])),
        "{preprocessing}"
    );
    assert_eq!(manifest["action_dim"], 7, "{manifest}");
    // The two views differ.
    let first = |cache: &Path| std::fs::read(cache.join("episodes/000000.safetensors")).unwrap();
    assert_ne!(first(&tmp.join("cache")), first(&image_1));

    let wrist = "observation.images.wrist";
    let line = refused(
        plannable()
            .arg("encode")
            .arg("--dataset")
            .arg(&dataset)
            .arg("--out")
            .arg(tmp.join("wrist"))
            .args(["--camera", wrist]),
    );
    for needle in [wrist, CAMERAS[0], CAMERAS[1]] {
        assert!(line.contains(needle), "{needle} not in: {line}");
    }
    assert!(!tmp.join("wrist/manifest.json").exists());
}

/// A Meta-World-shaped cache beside the Bridge one: the same thumbnail
/// latents (the manifest's encoder, tokens and width), but Meta-World's
/// 4-d actions in blocks of 2 env steps, its 7-d state and success labels.
fn meta_world_shaped(bridge: &Path, out: &Path) {
    let cache = LatentCache::open(bridge).unwrap();
    let mut manifest = cache.manifest.clone();
    manifest.action_dim = ACTION_DIM;
    manifest.env_steps_per_state = ENV_STEPS_PER_BLOCK;
    manifest.state_dim = STATE_DIM;
    manifest.success_labels = true;
    let block = manifest.block_dim();
    let mut writer = LatentCacheWriter::open(out, manifest).unwrap();
    for entry in &cache.index {
        let episode = cache.read_episode(entry).unwrap();
        let blocks = entry.states - 1;
        let mut entry = entry.clone();
        entry.mode = "expert".into();
        entry.success = Some(true);
        writer
            .write(&LatentEpisode {
                actions: (0..blocks * block)
                    .map(|i| ((i * 7919) % 200) as f32 / 100.0 - 1.0)
                    .collect(),
                state: vec![0.0; entry.states * STATE_DIM],
                latents: episode.latents,
                entry,
            })
            .unwrap();
    }
    writer.finish().unwrap();
}

/// `tmp/cache` and `tmp/model` hold the Bridge cache and its checkpoint.
fn a_checkpoint_is_refused_on_a_cache_of_another_action_shape(tmp: &Path) {
    let p = |name: &str| tmp.join(name);
    meta_world_shaped(&p("cache"), &p("metaworld"));
    train(&p("metaworld"), &p("metaworld-model"));
    let cases = [
        ("model", "metaworld", "action dimension 7", "has 4"),
        ("metaworld-model", "cache", "action dimension 4", "has 7"),
    ];
    for (model, cache, trained, evaluated) in cases {
        let checkpoint = p(model).display().to_string();
        let line = refused(&mut range(&p(cache), &checkpoint, &p("out")));
        for needle in [trained, evaluated, &checkpoint] {
            assert!(line.contains(needle), "{needle:?} not in: {line}");
        }
    }
    // The Meta-World-shaped checkpoint on its own cache is accepted (the
    // refusal is the shape's; the Bridge one was measured by the pipeline).
    let o = range(
        &p("metaworld"),
        &p("metaworld-model").display().to_string(),
        &p("ok"),
    )
    .output()
    .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn the_decode_benchmark_times_every_video_span_beside_pyav_or_names_its_set_up() {
    let dataset = fixture("bridge-v30");
    let out = ok(plannable()
        .args([
            "bench",
            "decode",
            "--repeats",
            "1",
            "--rounds",
            "1",
            "--no-reference",
        ])
        .arg("--dataset")
        .arg(&dataset));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("6 episodes x 2 video cameras"), "{text}");
    let row = text
        .lines()
        .find(|l| l.starts_with("| plannable read_frames"))
        .unwrap_or_else(|| panic!("no timing row in:\n{text}"));
    let fps: f64 = row.split('|').nth(2).unwrap().trim().parse().unwrap();
    assert!(fps > 0.0, "{row}");
    // With the reference: PyAV's row where `make bench-setup` installed it,
    // else one sentence naming that command.
    let with = plannable()
        .args(["bench", "decode", "--repeats", "1", "--rounds", "1"])
        .arg("--dataset")
        .arg(&dataset)
        .output()
        .unwrap();
    if with.status.success() {
        assert!(String::from_utf8_lossy(&with.stdout).contains("| PyAV in-process |"));
    } else {
        let line = refused(
            plannable()
                .args(["bench", "decode", "--repeats", "1", "--rounds", "1"])
                .arg("--dataset")
                .arg(&dataset),
        );
        assert!(line.contains("make bench-setup"), "{line}");
    }
}
