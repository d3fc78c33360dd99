//! Live latents equal the training cache's: a collected episode, encoded by
//! `plannable encode` and replayed in the real Meta-World from its reset,
//! gives exactly the cache's standardised latents through the planner's
//! world model (checkpoint -> encoder, pooling, statistics), both for the
//! frame history of the live loop and for a recorded rollout (the
//! demonstration path).

use plannable_collect::Mode;
use plannable_collect::{collect, CollectConfig};
use plannable_core::protocol::BLOCK_DIM;
use plannable_data::latents::{LatentDtype, Split};
use plannable_encoders::stage::{encode_dataset, EncodeConfig, LatentSource};
use plannable_model::train::{train, RunMode, TrainConfig};
use plannable_model::PredictorChoice;
use plannable_model::Standardiser;
use plannable_plan::cem::env_actions;
use plannable_plan::frame_history::FrameHistory;
use plannable_plan::{LiveWorldModel, WorldModelSpec};
use plannable_sim::{Env, MetaWorld, PythonEnv, RenderSettings, RenderWhen, Task};
use std::collections::BTreeMap;
use tch::{Device, Tensor};

#[test]
fn live_latents_of_a_replayed_collected_episode_equal_the_cache() {
    let python = PythonEnv::discover(None).expect("the project virtualenv (make setup)");
    let dir = tempfile::tempdir().unwrap();
    let (ds, latents, model) = (
        dir.path().join("ds"),
        dir.path().join("latents"),
        dir.path().join("model"),
    );
    let task = Task::parse("reach").unwrap();
    let collect_cfg = CollectConfig {
        tasks: vec![task.name().to_string()],
        episodes: BTreeMap::from([(Mode::Expert, 5)]),
        seed_base: 0,
        max_steps: 24,
        ..CollectConfig::default()
    };
    collect(&python, &[task], &collect_cfg, &ds, 2, |_, _| {}).unwrap();
    let pixels = plannable_encoders::zoo::load("pixels", None, Device::Cpu).unwrap();
    let encode_cfg = EncodeConfig {
        tokens: "2x4x4".parse().unwrap(),
        dtype: LatentDtype::F32,
        batch: 16,
        device: Device::Cpu,
        weights_sha256: None,
        preprocessing: pixels.preprocessing.to_string(),
        camera: None,
        episodes: None,
    };
    let (cache, _) = encode_dataset(
        LatentSource::Encoder(pixels.encoder.as_ref()),
        &ds,
        &latents,
        &encode_cfg,
        |_, _, _| {},
    )
    .unwrap();
    let train_cfg = TrainConfig {
        epochs: 1,
        h_train: 1,
        width: 16,
        depth: 1,
        heads: 2,
        ..TrainConfig::default()
    };
    train(&latents, &model, &train_cfg, RunMode::New, &mut ()).unwrap();

    let (world_model, identity) = LiveWorldModel::load(&WorldModelSpec {
        checkpoint: model,
        predictor: PredictorChoice::Trained,
        encoder_weights: None,
        device: Device::Cpu,
        precision: Default::default(),
    })
    .unwrap();
    assert_eq!(
        (identity.encoder.as_str(), identity.tokens.as_str()),
        ("pixels", "2x4x4")
    );

    // A validation episode: the statistics come from the others.
    let entry = cache
        .index
        .iter()
        .find(|e| e.split == Split::Validation)
        .expect("every fifth episode validates");
    let episode = cache.read_episode(entry).unwrap();
    let (expected, _) = Standardiser::of_cache(&cache).episode_tensors(&episode);
    let states = entry.states;
    assert!(
        states > 8,
        "the histories reach past the repeated first frame"
    );

    let mut env = MetaWorld::open(&python, task, Some(&RenderSettings::default())).unwrap();
    let (_, first) = env
        .reset(collect_cfg.seed_base + entry.episode, true)
        .unwrap();
    let first = first.expect("a rendered reset");
    let mut frames = FrameHistory::new();
    let mut recorded = vec![first.clone()];
    frames.push(0, first);
    let mut live = vec![world_model
        .encoder
        .encode(&frames.history(0).unwrap())
        .unwrap()];
    for t in 0..states - 1 {
        let block = &episode.actions[t * BLOCK_DIM..(t + 1) * BLOCK_DIM];
        let out = env.step(&env_actions(block), RenderWhen::Every).unwrap();
        let state = out.obs[1].state7();
        for (k, s) in state.iter().enumerate() {
            let cached = f64::from(episode.state[(t + 1) * 7 + k]);
            assert!((s - cached).abs() < 1e-5, "the replay follows the episode");
        }
        for (i, frame) in out.frames.into_iter().enumerate() {
            frames.push(2 * t + 1 + i, frame.clone());
            recorded.push(frame);
        }
        let history = frames.history(2 * (t + 1)).unwrap();
        live.push(world_model.encoder.encode(&history).unwrap());
    }
    let live = Tensor::cat(&live, 0);
    assert_eq!(live.size(), expected.size());
    let diff = (&live - &expected).abs().max().double_value(&[]);
    assert_eq!(diff, 0.0, "live latents differ from the cache's by {diff}");

    let ends: Vec<usize> = (0..states).map(|t| 2 * t).collect();
    let offline = world_model
        .encoder
        .encode_steps(|s| recorded.get(s), &ends)
        .unwrap();
    assert!(offline.equal(&expected), "the demonstration path agrees");
}
