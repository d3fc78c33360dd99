//! The built-in policy over the websocket (the real openpi protocol on
//! loopback, both ends in Rust) proposes exactly what it proposes
//! in-process for the same noise, and refuses bad requests with an error
//! frame, staying up.

use plannable_openpi::{bind, serve, Client, ClientError, ServerLimits};
use plannable_policy::checkpoint::{save, PolicyTrainingRecord};
use plannable_policy::chunk_policy::{ChunkPolicy, ChunkPolicyConfig};
use plannable_policy::remote::{RemotePolicy, RemoteSpec};
use plannable_policy::serve::ServedPolicy;
use plannable_policy::wire::{request, ObservationKeys};
use plannable_policy::{LocalPolicy, NoiseOrigin, PolicyObservation, ProposalSource};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tch::Device;

/// A random-weight built-in policy written as `train-policy` writes one.
fn random_policy(dir: &Path) {
    tch::manual_seed(3);
    let cfg = ChunkPolicyConfig {
        horizon: 12,
        action_dim: 4,
        state_dim: 7,
        tasks: vec!["door-open".into(), "reach".into()],
        width: 32,
        depth: 2,
        time_features: 8,
        flow_steps: 5,
        state_mean: vec![0.0; 7],
        state_std: vec![1.0; 7],
    };
    let policy = ChunkPolicy::new(cfg, Device::Cpu);
    let record = PolicyTrainingRecord {
        dataset: dir.to_path_buf(),
        episodes: 0,
        train_samples: 0,
        validation_samples: 0,
        settings: Default::default(),
        train_loss: vec![],
        validation_loss: vec![],
    };
    save(dir, &policy, record).unwrap();
}

/// Serves the policy in `dir` on an ephemeral loopback port; returns its URL.
fn start_server(dir: &Path) -> String {
    let served = ServedPolicy::new(
        LocalPolicy::open(dir, Device::Cpu).unwrap(),
        ObservationKeys::default(),
        0,
    );
    let listener = bind("127.0.0.1", 0).unwrap();
    let url = format!("ws://{}", listener.local_addr().unwrap());
    std::thread::spawn(move || serve(listener, Arc::new(served), ServerLimits::default()));
    url
}

#[test]
fn proposals_over_the_websocket_equal_the_in_process_ones_for_the_same_noise() {
    let dir = tempfile::tempdir().unwrap();
    random_policy(dir.path());
    let url = start_server(dir.path());
    let spec = RemoteSpec {
        url: url.clone(),
        keys: ObservationKeys::default(),
        timeout: Duration::from_secs(10),
    };
    let mut remote = RemotePolicy::connect(&spec).unwrap();
    let mut local = LocalPolicy::open(dir.path(), Device::Cpu).unwrap();
    assert_eq!(
        remote.noise_shape(),
        Some((12, 4)),
        "the metadata announces the noise"
    );
    let identity = remote.identity();
    assert_eq!(identity.noise, NoiseOrigin::Client);
    assert_eq!(identity.horizon, Some(12));
    assert_eq!(
        identity.metadata.as_ref().unwrap()["weights_sha256"],
        serde_json::Value::from(local.loaded().weights_sha256.clone())
    );
    let noise: Vec<Vec<f32>> = (0..3)
        .map(|p| {
            (0..48)
                .map(|i| ((i * 7 + p * 13) as f32 * 0.37).sin())
                .collect()
        })
        .collect();
    let rgb = vec![90u8; 256 * 256 * 3];
    let obs = PolicyObservation {
        image: Some(plannable_policy::Image {
            width: 256,
            height: 256,
            rgb: &rgb,
        }),
        state: [0.1, 0.6, 0.2, 0.5, 0.0, 0.7, 0.02],
        task: "door-open",
    };
    let over_the_wire = remote.propose(&obs, 3, Some(&noise)).unwrap();
    let in_process = local.propose(&obs, 3, Some(&noise)).unwrap();
    assert_eq!(over_the_wire, in_process);
    assert_ne!(
        over_the_wire[0], over_the_wire[1],
        "different noise, different chunks"
    );
    // An unknown task's prompt is refused with the server's reason, and the
    // server keeps serving.
    let unknown = PolicyObservation {
        task: "soccer",
        ..obs
    };
    let err = remote.propose(&unknown, 1, Some(&noise[..1])).unwrap_err();
    assert!(
        err.to_string()
            .contains("not the instruction of a task this policy was trained on"),
        "{err}"
    );
    let again = RemotePolicy::connect(&spec)
        .unwrap()
        .propose(&obs, 1, Some(&noise[..1]));
    assert_eq!(again.unwrap()[0], in_process[0]);
}

#[test]
fn malformed_requests_get_an_error_frame_naming_what_was_expected() {
    let dir = tempfile::tempdir().unwrap();
    random_policy(dir.path());
    let url = start_server(dir.path());
    let keys = ObservationKeys::default();
    let mut client = Client::connect(&url, Duration::from_secs(10)).unwrap();
    let mut bad = request(&keys, None, &[0.0; 7], "open the door", None);
    if let rmpv::Value::Map(entries) = &mut bad {
        entries.retain(|(k, _)| k.as_str() != Some("observation/state"));
    }
    match client.infer(&bad) {
        Err(ClientError::Server { last_line, .. }) => {
            assert!(last_line.contains("observation/state"), "{last_line}")
        }
        other => panic!("expected the server's error frame, got {other:?}"),
    }
    let mut client = Client::connect(&url, Duration::from_secs(10)).unwrap();
    let wrong_noise = request(
        &keys,
        None,
        &[0.0; 7],
        "open the door",
        Some((&[0.0; 8], (2, 4))),
    );
    match client.infer(&wrong_noise) {
        Err(ClientError::Server { last_line, .. }) => {
            assert!(last_line.contains("[12, 4]"), "{last_line}")
        }
        other => panic!("expected the server's error frame, got {other:?}"),
    }
}
