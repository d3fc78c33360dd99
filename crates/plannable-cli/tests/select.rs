//! Proposal selection end to end through the binary, on the real
//! Meta-World: `train-policy` on the tiny pipeline's dataset, the policy
//! alone (both baselines), selection by the simulator and the learned
//! critic in-process and over the websocket (`serve-policy`), a kill and
//! resume, openpi's own Python client against `serve-policy`, a server that
//! dies mid-run, and the refusals of bad input.

mod common;

use common::{
    assert_same_outcomes, by_key, kill_after_episodes, ok, pipeline, plannable, refused, stderr,
};
use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;

/// A built-in policy of 12-action chunks trained for 2 epochs on the tiny
/// pipeline's dataset (once per test binary).
fn policy() -> &'static Path {
    static POLICY: OnceLock<PathBuf> = OnceLock::new();
    POLICY.get_or_init(|| {
        let dataset = pipeline().latents.parent().unwrap().join("ds");
        let out = pipeline().latents.parent().unwrap().join("policy");
        let _ = std::fs::remove_dir_all(&out);
        let trained = ok(plannable()
            .args([
                "train-policy",
                "--epochs",
                "2",
                "--width",
                "32",
                "--horizon",
                "12",
            ])
            .arg("--data")
            .arg(&dataset)
            .arg("--out")
            .arg(&out));
        let text = String::from_utf8_lossy(&trained.stdout);
        assert!(text.contains("not a VLA"), "{text}");
        out
    })
}

/// `plan ARGS --tasks reach --max-steps 60 --episodes N --out OUT` (60
/// env steps: room for the expert's demonstration, which takes 30 to 57).
fn plan(args: &[&str], episodes: &str, out: &Path) -> Command {
    let mut cmd = plannable();
    cmd.arg("plan").args(args);
    cmd.args(["--tasks", "reach", "--max-steps", "60"]);
    cmd.args(["--episodes", episodes]).arg("--out").arg(out);
    cmd.stdout(Stdio::null()).stderr(Stdio::piped());
    cmd
}

/// A free loopback port (bound and released).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `serve-policy` on `port`, once it listens.
fn serve(port: u16) -> Child {
    let mut child = plannable()
        .args(["serve-policy", "--port", &port.to_string()])
        .arg("--checkpoint")
        .arg(policy())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(line.contains(&format!("ws://127.0.0.1:{port}")), "{line}");
    child
}

/// Stops a server started by [`serve`].
fn stop(mut server: Child) {
    server.kill().unwrap();
    server.wait().unwrap();
}

fn run(cmd: &mut Command) {
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{cmd:?}: {}", stderr(&out));
}

#[test]
fn selection_runs_resume_and_the_websocket_gives_the_in_process_run() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let pol = policy().to_str().unwrap();
    let select = [
        "sim",
        "--controller",
        "select",
        "--num-proposals",
        "4",
        "--policy",
    ];
    // In-process, uninterrupted; then killed after one episode and resumed.
    run(&mut plan(&[&select[..], &[pol]].concat(), "3", &p("whole")));
    let mut cmd = plan(&[&select[..], &[pol]].concat(), "3", &p("resumed"));
    assert!(kill_after_episodes(&mut cmd, &p("resumed"), 1) < 3);
    run(&mut plan(
        &[&select[..], &[pol]].concat(),
        "3",
        &p("resumed"),
    ));
    assert_same_outcomes(&p("whole"), &p("resumed"));
    let records = by_key(&p("whole"));
    assert!(records.values().all(|r| r.outcome.omitted.is_none()));
    let record = records.values().next().unwrap();
    let controller = &record.settings["controller"];
    assert_eq!(controller["kind"], "select");
    assert_eq!(
        controller["policy"]["weights_sha256"]
            .as_str()
            .unwrap()
            .len(),
        64
    );
    assert!(record
        .outcome
        .trace
        .iter()
        .all(|t| t.proposal.is_some_and(|i| i < 4)));
    assert!(record.outcome.timing.iter().any(|(k, _)| k == "policy"));
    // The same proposals through serve-policy: the same episodes (the URL
    // and metadata make it another condition, in another file).
    let port = free_port();
    let server = serve(port);
    let url = format!("ws://127.0.0.1:{port}");
    run(&mut plan(
        &[&select[..], &[&url]].concat(),
        "3",
        &p("websocket"),
    ));
    stop(server);
    let websocket = by_key(&p("websocket"));
    for (key, record) in &records {
        assert_eq!(
            websocket[key].outcome.actions, record.outcome.actions,
            "{key:?}"
        );
    }
}

#[test]
fn the_policy_alone_and_the_learned_critic_run_and_record_what_they_are() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let pol = policy().to_str().unwrap();
    for baseline in ["chunk", "per-step"] {
        run(&mut plan(
            &["policy", "--baseline", baseline, "--policy", pol],
            "1",
            &p(baseline),
        ));
        let record = by_key(&p(baseline)).into_values().next().unwrap();
        assert!(record.outcome.omitted.is_none() && !record.outcome.trace.is_empty());
        assert_eq!(record.settings["critic"], "none");
        assert_eq!(record.settings["controller"]["baseline"], baseline);
        assert!(record.outcome.trace.iter().all(|t| t.proposal.is_none()));
    }
    let checkpoint = pipeline().checkpoint.to_str().unwrap();
    run(&mut plan(
        &[
            "model",
            "--checkpoint",
            checkpoint,
            "--controller",
            "select",
            "--policy",
            pol,
        ],
        "1",
        &p("learned"),
    ));
    let record = by_key(&p("learned")).into_values().next().unwrap();
    assert!(record.outcome.omitted.is_none() && !record.outcome.trace.is_empty());
    assert_eq!(record.settings["controller"]["num_proposals"], 8);
    assert!(record
        .outcome
        .trace
        .iter()
        .all(|t| t.proposal.is_some_and(|i| i < 8)));
}

#[test]
fn openpis_python_client_drives_serve_policy() {
    let port = free_port();
    let server = serve(port);
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    let script = r#"
import json, sys
import numpy as np
from openpi_client import websocket_client_policy
client = websocket_client_policy.WebsocketClientPolicy(host="127.0.0.1", port=int(sys.argv[1]))
meta = client.get_server_metadata()
obs = {"observation/image": np.zeros((224, 224, 3), np.uint8),
       "observation/state": np.array([0, 0.6, 0.2, 1, 0, 0.6, 0.02], np.float32),
       "prompt": "reach the goal position"}
a, b = client.infer(obs), client.infer(obs)
noise = np.full((12, 4), 0.5, np.float32)
c, d = client.infer({**obs, "noise": noise}), client.infer({**obs, "noise": noise})
print(json.dumps({"shape": list(a["actions"].shape), "dtype": str(a["actions"].dtype),
    "kind": meta["policy"], "noise_shape": meta["noise_shape"],
    "independent": bool((a["actions"] != b["actions"]).any()),
    "same_noise_same_chunk": bool((c["actions"] == d["actions"]).all()),
    "timing": "infer_ms" in a["server_timing"]}))
"#;
    let out = Command::new(&python)
        .arg("-c")
        .arg(script)
        .arg(port.to_string())
        .output()
        .unwrap();
    stop(server);
    assert!(
        out.status.success(),
        "openpi-client (installed by scripts/setup.sh) failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(got["shape"], serde_json::json!([12, 4]));
    assert_eq!(got["dtype"], "float32");
    assert!(got["kind"].as_str().unwrap().contains("not a VLA"));
    assert_eq!(got["noise_shape"], serde_json::json!([12, 4]));
    assert_eq!(
        got["independent"], true,
        "its own noise differs per request"
    );
    assert_eq!(got["same_noise_same_chunk"], true);
    assert_eq!(got["timing"], true);
}

#[test]
fn a_server_that_dies_mid_run_stops_it_keeping_every_finished_episode() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results");
    let port = free_port();
    let server = serve(port);
    let url = format!("ws://127.0.0.1:{port}");
    let args = [
        "sim",
        "--controller",
        "select",
        "--num-proposals",
        "2",
        "--policy",
        &url,
    ];
    let mut cmd = plan(&args, "4", &out);
    cmd.args(["--jobs", "1"]);
    let mut child = cmd.spawn().unwrap();
    while common::by_key_or_empty(&out) < 1 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    stop(server);
    let status = child.wait().unwrap();
    let text = std::io::read_to_string(child.stderr.take().unwrap()).unwrap();
    let finished = common::by_key_or_empty(&out);
    if finished < 4 {
        assert_eq!(status.code(), Some(1), "{text}");
        let errors: Vec<&str> = text.lines().filter(|l| l.starts_with("error:")).collect();
        assert_eq!(errors.len(), 1, "{text}");
        assert!(errors[0].contains(&url), "{}", errors[0]);
    }
    // A new server on the same port: the rerun resumes and completes.
    let server = serve(port);
    run(&mut plan(&args, "4", &out));
    stop(server);
    assert_eq!(by_key(&out).len(), 4);
}

#[test]
fn bad_policy_settings_are_refused_in_one_sentence() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results");
    let pol = policy().to_str().unwrap();
    let select = |extra: &[&str]| {
        let mut cmd = plan(
            &[&["sim", "--controller", "select"][..], extra].concat(),
            "1",
            &out,
        );
        cmd.stderr(Stdio::piped());
        cmd
    };
    let line = refused(&mut select(&["--num-proposals", "0", "--policy", pol]));
    assert!(line.contains("--num-proposals 0"), "{line}");
    let line = refused(&mut select(&[]));
    assert!(line.contains("needs --policy"), "{line}");
    let port = free_port();
    let line = refused(&mut select(&[
        "--policy",
        &format!("ws://127.0.0.1:{port}"),
    ]));
    assert!(
        line.contains("no policy server is listening") && line.contains(&port.to_string()),
        "{line}"
    );
    let line = refused(&mut select(&["--policy", "wss://example.org"]));
    assert!(
        line.contains("--policy") && line.contains("ws://"),
        "{line}"
    );
    let line = refused(&mut select(&["--policy", "/no/such/policy"]));
    assert!(line.contains("holds no built-in policy"), "{line}");
    let line = refused(&mut select(&["--policy", pol, "--temperature", "0"]));
    assert!(line.contains("--temperature 0"), "{line}");
    let line = refused(
        plannable()
            .args(["plan", "sim", "--tasks", "reach", "--out"])
            .arg(&out)
            .args(["--policy", pol]),
    );
    assert!(line.contains("--controller select"), "{line}");
    assert!(!out.exists(), "no results file for a refused run");
}
