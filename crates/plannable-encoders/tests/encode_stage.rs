//! `encode_dataset` on a small LeRobot dataset written with plannable's own
//! writer (random frames, no simulator needed): the cache holds what the
//! encoder computes for each state's history, the action blocks and the
//! split; reruns resume; unusable datasets and grids are refused.

use plannable_core::Classify;
use plannable_data::columns::{ACTION_KEY, IMAGE_KEY, STATE_KEY};
use plannable_data::latents::{LatentCache, LatentDtype, Split};
use plannable_data::lerobot::{
    encode_png_rgb, DatasetInfo, Dtype, EpisodeBuffer, FeatureSpec, LeRobotWriter,
};
use plannable_encoders::stage::{
    encode_dataset, history_indices, EncodeConfig, EncodeReport, EncodeStageError, LatentSource,
};
use plannable_encoders::{Encoder, Pixels, PrivilegedState, TokenSpec};
use std::path::Path;
use tch::{Device, Kind, Tensor};

fn info(with_images: bool) -> DatasetInfo {
    let mut info = DatasetInfo::new(80, Some("sawyer".into()))
        .with_feature(FeatureSpec::vector(STATE_KEY, Dtype::Float32, 7))
        .with_feature(FeatureSpec::vector(ACTION_KEY, Dtype::Float32, 4));
    if with_images {
        info = info.with_feature(FeatureSpec::image(IMAGE_KEY, 256, 256));
    }
    info
}

/// Frame `i` of episode `e`: a deterministic pattern.
fn frame(e: u64, i: usize) -> Vec<u8> {
    (0..256 * 256 * 3)
        .map(|p| ((p * 7 + i * 13 + e as usize * 31) % 251) as u8)
        .collect()
}

/// The 7-d state recorded at frame `i`.
fn recorded_state(i: usize) -> [f32; 7] {
    std::array::from_fn(|k| i as f32 + 0.25 * k as f32)
}

fn write_dataset(dir: &Path, episodes: u64, frames: usize, with_images: bool) {
    let info = info(with_images);
    let mut w = LeRobotWriter::create(dir, info.clone()).unwrap();
    for e in 0..episodes {
        let mut buf = EpisodeBuffer::new(&info, "reach");
        for i in 0..frames {
            if with_images {
                buf.push_image(IMAGE_KEY, encode_png_rgb(256, 256, &frame(e, i)).unwrap())
                    .unwrap();
            }
            buf.push_f32(STATE_KEY, &recorded_state(i)).unwrap();
            buf.push_f32(ACTION_KEY, &[i as f32, e as f32, 0.5, -0.5])
                .unwrap();
            buf.end_frame().unwrap();
        }
        buf.set_extra("plannable/task", "reach");
        buf.set_extra("plannable/mode", "expert");
        buf.set_extra("plannable/episode", e as i64);
        w.write_episode(&buf.finish().unwrap()).unwrap();
    }
}

/// `encode_dataset` of the dataset `ds` into `out` by the pixel encoder
/// with `tokens`, in float32 batches of 3, ignoring progress.
fn encode_pixels(
    ds: &Path,
    out: &Path,
    tokens: TokenSpec,
) -> Result<(LatentCache, EncodeReport), EncodeStageError> {
    let cfg = EncodeConfig {
        tokens,
        dtype: LatentDtype::F32,
        batch: 3,
        device: Device::Cpu,
        weights_sha256: None,
        preprocessing: "test".into(),
        camera: None,
        episodes: None,
    };
    encode_dataset(LatentSource::Encoder(&Pixels), ds, out, &cfg, |_, _, _| {})
}

#[test]
fn state_latents_equal_the_recorded_state_exactly_without_frames() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    write_dataset(&ds, 2, 9, false);
    // The state column of frame i is [i + 0.25 * k for k in 0..7]: distinct values.
    let cfg = EncodeConfig {
        tokens: TokenSpec::Pooled,
        dtype: LatentDtype::F32,
        batch: 3,
        device: Device::Cpu,
        weights_sha256: None,
        preprocessing: PrivilegedState::State7.description().into(),
        camera: None,
        episodes: None,
    };
    let source = LatentSource::State(PrivilegedState::State7);
    let (cache, report) =
        encode_dataset(source, &ds, &dir.path().join("cache"), &cfg, |_, _, _| {}).unwrap();
    assert_eq!(cache.manifest.encoder, "state");
    assert!(!cache.manifest.pretrained);
    assert_eq!(
        (cache.manifest.tokens_per_state, cache.manifest.dim),
        (1, 7)
    );
    assert_eq!(report.states, 2 * 5);
    for entry in &cache.index {
        let ep = cache.read_episode(entry).unwrap();
        let expected: Vec<f32> = (0..5).flat_map(|t| recorded_state(2 * t)).collect();
        assert_eq!(ep.latents, expected, "latent t is the state of frame 2t");
        assert_eq!(ep.latents, ep.state);
    }
    // A grid cannot reduce one token; the full observation needs its column.
    let grid = EncodeConfig {
        tokens: TokenSpec::Grid([2, 1, 1]),
        ..cfg.clone()
    };
    let err = encode_dataset(source, &ds, &dir.path().join("g"), &grid, |_, _, _| {});
    assert!(err.is_err());
    let obs = LatentSource::State(PrivilegedState::Observation);
    let err = encode_dataset(obs, &ds, &dir.path().join("o"), &cfg, |_, _, _| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("observation.environment_state"), "{err}");
}

#[test]
fn the_cache_holds_each_states_encoding_blocks_and_split_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let cache_dir = dir.path().join("cache");
    // 10 frames = 9 env actions: states at frames 0, 2, 4, 6, 8.
    write_dataset(&ds, 5, 10, true);
    let (cache, report) = encode_pixels(&ds, &cache_dir, TokenSpec::Grid([2, 4, 4])).unwrap();
    assert_eq!((report.episodes, report.skipped, report.states), (5, 0, 25));
    assert_eq!(cache.manifest.tokens_per_state, 32);
    let splits: Vec<Split> = cache.index.iter().map(|e| e.split).collect();
    assert_eq!(
        splits.iter().filter(|s| **s == Split::Validation).count(),
        1
    );
    assert_eq!(
        cache.index[4].split,
        Split::Validation,
        "the fifth episode validates"
    );

    let ep = cache.read_episode(&cache.index[1]).unwrap();
    assert_eq!(ep.entry.states, 5);
    // Action block 2 = env actions 4 and 5 of episode 1.
    assert_eq!(
        &ep.actions[16..24],
        &[4.0, 1.0, 0.5, -0.5, 5.0, 1.0, 0.5, -0.5]
    );
    assert_eq!(
        &ep.state[7 * 3..7 * 4],
        &recorded_state(6),
        "state 3 is frame 6's"
    );

    // State 3 is the encoding of the history ending at frame 6.
    let frames: Vec<u8> = history_indices(6)
        .iter()
        .flat_map(|&i| frame(1, i as usize))
        .collect();
    let history = Tensor::from_slice(&frames).view([1, 16, 256, 256, 3]);
    let direct = TokenSpec::Grid([2, 4, 4])
        .reduce(&Pixels.encode(&history).unwrap())
        .unwrap();
    let direct: Vec<f32> = Vec::try_from(direct.flatten(0, -1).to_kind(Kind::Float)).unwrap();
    let width = 32 * 48;
    let cached = &ep.latents[3 * width..4 * width];
    let max_err = cached
        .iter()
        .zip(&direct)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(max_err < 1e-6, "{max_err}");

    // Statistics come from the training split only.
    let train_states: usize = cache
        .index
        .iter()
        .filter(|e| e.split == Split::Train)
        .map(|e| e.states)
        .sum();
    assert_eq!(train_states, 20);
    assert_eq!(cache.mean.len(), width);

    let stats_before = std::fs::read(cache_dir.join("stats.safetensors")).unwrap();
    let (_, again) = encode_pixels(&ds, &cache_dir, TokenSpec::Grid([2, 4, 4])).unwrap();
    assert_eq!((again.skipped, again.states), (5, 0));
    assert_eq!(
        std::fs::read(cache_dir.join("stats.safetensors")).unwrap(),
        stats_before
    );
}

#[test]
fn datasets_without_frames_and_grids_that_do_not_divide_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("no-images");
    write_dataset(&ds, 1, 4, false);
    let err = encode_pixels(&ds, &dir.path().join("c"), TokenSpec::Pooled).unwrap_err();
    assert!(matches!(err, EncodeStageError::Unusable { .. }), "{err}");
    assert!(
        err.to_string().contains("no image or video feature"),
        "{err}"
    );
    assert!(err.is_input_error());

    let ds = dir.path().join("ok");
    write_dataset(&ds, 1, 4, true);
    let err = encode_pixels(&ds, &dir.path().join("c2"), TokenSpec::Grid([3, 3, 3])).unwrap_err();
    assert!(err.to_string().contains("3x3x3 does not divide"), "{err}");
    assert!(
        !dir.path().join("c2").exists(),
        "nothing is written for a refused grid"
    );
}
