//! The Rust client and server against the real openpi wheels
//! (`openpi-server==0.1.0`, `openpi-client==0.1.2`) in the project
//! virtualenv, over loopback. These tests fail, never skip, when the
//! virtualenv or the packages are missing: run `scripts/setup.sh`.

mod common;

use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::*;
use plannable_openpi::{
    health_check, map_get, Client, ClientError, NdArray, NpScalar, ServerLimits,
};
use rmpv::Value;
use serde_json::Value as Json;

const TIMEOUT: Duration = Duration::from_secs(20);

/// `<workspace>/.venv/bin/python`, checked to import the openpi wheels.
fn python() -> PathBuf {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let root = manifest
        .parent()
        .and_then(|p| p.parent())
        .expect("the crate is not under <workspace>/crates");
    let python = root.join(".venv/bin/python");
    assert!(
        python.exists(),
        "the openpi peer tests need the project virtualenv's interpreter {}, which is missing; run scripts/setup.sh",
        python.display()
    );
    let check = Command::new(&python)
        .args([
            "-c",
            "import openpi_client.websocket_client_policy, openpi_server.websocket_policy_server",
        ])
        .output()
        .expect("running the virtualenv's python failed");
    assert!(
        check.status.success(),
        "the virtualenv {} cannot import openpi_client and openpi_server (run scripts/setup.sh): {}",
        python.display(),
        String::from_utf8_lossy(&check.stderr)
    );
    python
}

fn peer_script() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/openpi_peer.py")
}

/// Collects a child's stderr in the background, for failure messages.
fn collect(stream: impl Read + Send + 'static) -> Arc<Mutex<String>> {
    let text = Arc::new(Mutex::new(String::new()));
    let sink = Arc::clone(&text);
    std::thread::spawn(move || {
        let mut reader = BufReader::new(stream);
        let mut line = String::new();
        while reader.read_line(&mut line).map(|n| n > 0).unwrap_or(false) {
            sink.lock().unwrap().push_str(&line);
            line.clear();
        }
    });
    text
}

/// The Python openpi server, killed when dropped.
struct PythonServer {
    child: Child,
    url: String,
    stderr: Arc<Mutex<String>>,
}

impl PythonServer {
    fn start() -> PythonServer {
        let port = free_port();
        let mut child = Command::new(python())
            .arg(peer_script())
            .args(["serve", &port.to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("starting openpi_peer.py serve failed");
        let stderr = collect(child.stderr.take().unwrap());
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = BufReader::new(stdout).read_line(&mut line);
            let _ = tx.send(line);
        });
        let mut server = PythonServer {
            child,
            url: format!("ws://127.0.0.1:{port}"),
            stderr,
        };
        let line = rx.recv_timeout(Duration::from_secs(60)).unwrap_or_default();
        if line.trim() != format!("ready {port}") {
            let status = server.child.try_wait();
            panic!(
                "the Python openpi server did not report \"ready {port}\" (got {line:?}, status {status:?}); its stderr:\n{}",
                server.stderr()
            );
        }
        server
    }

    fn stderr(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }
}

impl Drop for PythonServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn rust_client_against_the_python_openpi_server() {
    let server = PythonServer::start();
    let url = server.url.clone();
    let mut client = Client::connect(&url, TIMEOUT)
        .unwrap_or_else(|e| panic!("{e}; the server's stderr:\n{}", server.stderr()));

    let metadata = client.metadata();
    assert_eq!(
        map_get(metadata, "peer").and_then(Value::as_str),
        Some("openpi-server 0.1.0")
    );
    let pose = NdArray::from_value(map_get(metadata, "reset_pose").unwrap())
        .unwrap()
        .unwrap();
    assert_eq!(
        (pose.dtype.as_str(), pose.shape.as_slice()),
        ("<f8", &[3usize][..])
    );
    assert_eq!(pose.to_f32().unwrap(), vec![0.0, -1.5, 1.5]);

    let states: [&[f32]; 3] = [&[0.5, -1.0], &[0.0, 2.0, 0.25], &[-3.0]];
    for (i, state) in states.iter().enumerate() {
        let mut obs = observation(state, &format!("step {i}"));
        let pixels: Vec<u8> = (0..224 * 224 * 3).map(|i| (i % 251) as u8).collect();
        let sum: u64 = pixels.iter().map(|&b| b as u64).sum();
        if i == 0 {
            if let Value::Map(entries) = &mut obs {
                let image = NdArray::from_u8(vec![224, 224, 3], pixels).unwrap();
                entries.push((Value::from("observation/image"), image.to_value()));
            }
        }
        let reply = client
            .infer(&obs)
            .unwrap_or_else(|e| panic!("{e}; stderr:\n{}", server.stderr()));
        let (array, values) = actions_of(&reply);
        assert_eq!(array.dtype, "<f8");
        assert_eq!(array.shape, vec![3, state.len()]);
        assert_eq!(values, expected_actions(state));
        assert_eq!(
            map_get(&reply, "state_dtype").and_then(Value::as_str),
            Some("<f4")
        );
        assert_eq!(
            map_get(&reply, "prompt").and_then(Value::as_str),
            Some(format!("step {i}").as_str())
        );
        let flag = NpScalar::from_value(map_get(&reply, "flag").unwrap())
            .unwrap()
            .unwrap();
        assert_eq!(
            (flag.dtype.as_str(), &flag.value),
            ("|b1", &Value::Boolean(true))
        );
        if i == 0 {
            assert_eq!(
                map_get(&reply, "image_sum").and_then(Value::as_u64),
                Some(sum)
            );
            let shape = map_get(&reply, "image_shape")
                .and_then(Value::as_array)
                .unwrap();
            assert_eq!(
                shape,
                &vec![Value::from(224), Value::from(224), Value::from(3)]
            );
        }
        let timing = map_get(&reply, "server_timing").unwrap();
        assert!(matches!(map_get(timing, "infer_ms"), Some(Value::F64(_))));
        assert_eq!(
            map_get(timing, "prev_total_ms").is_some(),
            i > 0,
            "prev_total_ms on reply {i}"
        );
    }

    let err = client
        .infer(&map(vec![("fail", Value::Boolean(true))]))
        .unwrap_err();
    match &err {
        ClientError::Server {
            last_line,
            traceback,
            ..
        } => {
            assert_eq!(last_line, "ValueError: the peer policy was asked to fail");
            assert!(
                traceback.starts_with("Traceback (most recent call last):"),
                "{traceback}"
            );
        }
        other => panic!("expected the server's traceback, got {other:?}"),
    }
    // The Python server closed that connection and keeps serving.
    client.reconnect().unwrap();
    let (_, values) = actions_of(&client.infer(&observation(&[2.0], "after")).unwrap());
    assert_eq!(values, expected_actions(&[2.0]));
    assert!(health_check(&url, TIMEOUT).unwrap());
}

#[test]
fn python_openpi_client_against_the_rust_server() {
    let python = python();
    let url = start_server(TestPolicy::default(), ServerLimits::default());
    let port = url.rsplit(':').next().unwrap().to_string();
    let mut child = Command::new(python)
        .arg(peer_script())
        .args(["client", &port])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting openpi_peer.py client failed");
    let stdout = collect(child.stdout.take().unwrap());
    let stderr = collect(child.stderr.take().unwrap());
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "openpi_peer.py client did not finish within 60 s; stderr:\n{}",
                stderr.lock().unwrap()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    // Let the reader threads see the end of the pipes.
    std::thread::sleep(Duration::from_millis(100));
    let out = stdout.lock().unwrap().clone();
    assert!(
        status.success(),
        "openpi_peer.py client failed ({status}); stderr:\n{}",
        stderr.lock().unwrap()
    );
    let report: Json = serde_json::from_str(out.trim())
        .unwrap_or_else(|e| panic!("openpi_peer.py client printed no JSON ({e}): {out:?}"));

    let metadata = &report["metadata"]["items"];
    assert_eq!(metadata["peer"]["value"], "plannable-openpi");
    assert_eq!(metadata["action_horizon"]["value"], 3);
    assert_eq!(metadata["reset_pose"]["type"], "ndarray");
    assert_eq!(metadata["reset_pose"]["dtype"], "<f4");
    assert_eq!(
        metadata["reset_pose"]["values"],
        serde_json::json!([0.0, -1.5, 1.5])
    );

    let replies = report["replies"].as_array().unwrap();
    assert_eq!(replies.len(), 3);
    for (i, entry) in replies.iter().enumerate() {
        let state: Vec<f32> = entry["state"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        let reply = &entry["reply"]["items"];
        let actions = &reply["actions"];
        assert_eq!(actions["type"], "ndarray", "reply {i}: {reply}");
        assert_eq!(actions["dtype"], "<f4");
        assert_eq!(actions["shape"], serde_json::json!([3, state.len()]));
        let values: Vec<f32> = actions["values"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(values, expected_actions(&state));
        assert_eq!(reply["prompt"]["value"], format!("step {i}"));
        assert_eq!(reply["flag"]["type"], "npgeneric");
        assert_eq!(reply["flag"]["dtype"], "|b1");
        assert_eq!(reply["flag"]["value"], true);
        let timing = &reply["server_timing"]["items"];
        assert_eq!(timing["infer_ms"]["type"], "float");
        assert_eq!(
            timing.get("prev_total_ms").is_some(),
            i > 0,
            "prev_total_ms on reply {i}"
        );
    }
    let pixels_sum: u64 = (0..224 * 224 * 3u64).map(|i| i % 251).sum();
    assert_eq!(
        replies[0]["reply"]["items"]["image_sum"]["value"],
        pixels_sum
    );
    assert_eq!(report["error_last_line"], FAIL_MESSAGE);
    assert_eq!(report["healthz"], serde_json::json!([200, "OK\n"]));
}
