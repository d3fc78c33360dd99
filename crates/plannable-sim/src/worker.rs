//! The Meta-World backend: one Python worker process per env, driven over the
//! protocol of `docs/worker-protocol.md`.

use crate::env::{
    Action, AppliedRender, BranchOutcome, Env, Frame, Observation, RenderSettings, RenderWhen,
    SimState, StepOutcome,
};
use crate::error::SimError;
use crate::python::PythonEnv;
use crate::tasks::Task;
use crate::wire::{read_frame, write_frame, NdArray, PROTOCOL_VERSION};
use plannable_core::protocol::{ACTION_DIM, OBS_DIM, STATE_DIM};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::io::{BufRead, BufReader, BufWriter};
use std::process::{Child, ChildStdin, ChildStdout, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// How many of the worker's last stderr lines an error carries.
const STDERR_TAIL_LINES: usize = 40;

/// A request, tagged by its `op` field.
#[derive(Serialize)]
#[serde(tag = "op", rename_all = "snake_case")]
enum Request<'a> {
    Hello,
    Tasks,
    Make {
        task: &'a str,
        render: Option<&'a RenderSettings>,
    },
    Reset {
        seed: u64,
        render: bool,
    },
    Step {
        actions: NdArray,
        render: &'a str,
    },
    Render,
    ExpertAction,
    GetState,
    SetState {
        #[serde(with = "serde_bytes")]
        state: &'a [u8],
    },
    Branch {
        actions: NdArray,
        success: bool,
    },
    Bench {
        steps: u64,
        render: bool,
    },
    Close,
}

impl Request<'_> {
    fn op(&self) -> &'static str {
        match self {
            Request::Hello => "hello",
            Request::Tasks => "tasks",
            Request::Make { .. } => "make",
            Request::Reset { .. } => "reset",
            Request::Step { .. } => "step",
            Request::Render => "render",
            Request::ExpertAction => "expert_action",
            Request::GetState => "get_state",
            Request::SetState { .. } => "set_state",
            Request::Branch { .. } => "branch",
            Request::Bench { .. } => "bench",
            Request::Close => "close",
        }
    }
}

/// The part every reply has.
#[derive(Deserialize)]
struct Status {
    ok: bool,
    #[serde(default)]
    kind: Option<String>,
    #[serde(default)]
    error: Option<String>,
}

/// What a worker says about itself in `hello`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, Eq)]
pub struct WorkerInfo {
    /// Protocol version.
    pub protocol: u32,
    /// CPython version.
    pub python: String,
    /// numpy version.
    pub numpy: String,
    /// MuJoCo version.
    pub mujoco: String,
    /// Meta-World version.
    pub metaworld: String,
    /// Gymnasium version.
    pub gymnasium: String,
    /// The MuJoCo GL backend.
    pub gl: String,
}

#[derive(Deserialize)]
struct TasksReply {
    tasks: Vec<String>,
}

#[derive(Deserialize)]
struct MakeReply {
    render: Option<AppliedRender>,
}

#[derive(Deserialize)]
struct ResetReply {
    obs: NdArray,
    #[serde(default)]
    frame: Option<NdArray>,
}

#[derive(Deserialize)]
struct StepReply {
    obs: NdArray,
    reward: NdArray,
    success: NdArray,
    truncated: bool,
    #[serde(default)]
    frames: Option<NdArray>,
}

#[derive(Deserialize)]
struct FrameReply {
    frame: NdArray,
}

#[derive(Deserialize)]
struct ActionReply {
    action: NdArray,
}

#[derive(Deserialize)]
struct StateReply {
    #[serde(with = "serde_bytes")]
    state: Vec<u8>,
}

#[derive(Deserialize)]
struct ObsReply {
    obs: NdArray,
}

#[derive(Deserialize)]
struct BranchReply {
    states: NdArray,
    #[serde(default)]
    success: Option<NdArray>,
    seconds: f64,
}

#[derive(Deserialize)]
struct BenchReply {
    seconds: f64,
}

#[derive(Deserialize)]
struct Empty {}

/// A live worker process and its pipes.
struct Process {
    child: Child,
    stdin: BufWriter<ChildStdin>,
    stdout: BufReader<ChildStdout>,
    stderr_tail: Arc<Mutex<VecDeque<String>>>,
    stderr_thread: Option<JoinHandle<()>>,
}

/// A Meta-World env in its own worker process.
pub struct MetaWorld {
    python: PythonEnv,
    process: Process,
    info: WorkerInfo,
    task: Option<Task>,
    render: Option<AppliedRender>,
}

impl MetaWorld {
    /// Starts a worker and checks its protocol version. No env exists until
    /// [`MetaWorld::make`].
    pub fn spawn(python: &PythonEnv) -> Result<MetaWorld, SimError> {
        let mut process = Process::start(python)?;
        let info: WorkerInfo = match process.call(&Request::Hello, None) {
            Ok(info) => info,
            Err(e) => {
                process.kill();
                return Err(e);
            }
        };
        if info.protocol != PROTOCOL_VERSION {
            process.kill();
            return Err(SimError::ProtocolVersion {
                expected: PROTOCOL_VERSION,
                found: info.protocol,
            });
        }
        Ok(MetaWorld {
            python: python.clone(),
            process,
            info,
            task: None,
            render: None,
        })
    }

    /// Starts a worker and makes `task` in it. With rendering on the default
    /// EGL backend, a failure to create the GL context falls back to OSMesa.
    pub fn open(
        python: &PythonEnv,
        task: Task,
        render: Option<&RenderSettings>,
    ) -> Result<MetaWorld, SimError> {
        let mut env = MetaWorld::spawn(python)?;
        match env.make(task, render) {
            Ok(()) => Ok(env),
            Err(SimError::Env { message, .. })
                if render.is_some() && python.gl == "egl" && is_gl_failure(&message) =>
            {
                tracing::warn!("EGL rendering failed ({message}); falling back to OSMesa");
                let mut env = MetaWorld::spawn(&python.with_gl("osmesa"))?;
                env.make(task, render)?;
                Ok(env)
            }
            Err(e) => Err(e),
        }
    }

    /// What the worker reported about itself.
    pub fn info(&self) -> &WorkerInfo {
        &self.info
    }

    /// The worker's process id.
    pub fn pid(&self) -> u32 {
        self.process.child.id()
    }

    /// The task whose env is made, if any.
    pub fn current_task(&self) -> Option<Task> {
        self.task
    }

    /// The interpreter this worker runs in.
    pub fn python(&self) -> &PythonEnv {
        &self.python
    }

    /// The render settings the worker applied, if rendering is on.
    pub fn applied_render(&self) -> Option<&AppliedRender> {
        self.render.as_ref()
    }

    /// The task names the installed Meta-World offers.
    pub fn installed_tasks(&mut self) -> Result<Vec<String>, SimError> {
        let reply: TasksReply = self.call(&Request::Tasks)?;
        Ok(reply.tasks)
    }

    /// Builds the env for `task` (replacing any previous one).
    pub fn make(&mut self, task: Task, render: Option<&RenderSettings>) -> Result<(), SimError> {
        let name = task.name();
        self.task = Some(task);
        let reply: MakeReply = self.call(&Request::Make { task: name, render })?;
        self.render = reply.render.map(|mut r| {
            r.gl = self.info.gl.clone();
            r
        });
        Ok(())
    }

    /// Times `steps` plain-Python env steps inside the worker (the baseline of
    /// the worker-overhead benchmark).
    pub fn bench_in_python(&mut self, steps: u64, render: bool) -> Result<f64, SimError> {
        let reply: BenchReply = self.call(&Request::Bench { steps, render })?;
        Ok(reply.seconds)
    }

    /// Asks the worker to exit and waits for it.
    pub fn close(mut self) -> Result<(), SimError> {
        let _: Empty = self.call(&Request::Close)?;
        self.process.wait_briefly();
        Ok(())
    }

    fn call<T: DeserializeOwned>(&mut self, request: &Request) -> Result<T, SimError> {
        let task = self.task.map(|t| t.name().to_string());
        self.process.call(request, task.as_deref())
    }

    fn frame_of(&self, array: NdArray, field: &str) -> Result<Vec<Frame>, SimError> {
        let (w, h) = self
            .render
            .as_ref()
            .map(|r| (r.width, r.height))
            .ok_or_else(|| protocol("render", "a frame arrived but rendering is off"))?;
        let per = (w * h * 3) as usize;
        let bytes = array.into_u8(field).map_err(|m| protocol(field, m))?;
        if !bytes.len().is_multiple_of(per) {
            return Err(protocol(field, "frame bytes are not whole frames"));
        }
        Ok(bytes
            .chunks_exact(per)
            .map(|c| Frame {
                width: w,
                height: h,
                rgb: c.to_vec(),
            })
            .collect())
    }

    fn task_or_err(&self) -> Result<Task, SimError> {
        self.task
            .ok_or_else(|| protocol("make", "no env was made in this worker"))
    }
}

impl Env for MetaWorld {
    fn task(&self) -> Task {
        self.task.expect("MetaWorld::task called before make")
    }

    fn reset(&mut self, seed: u64, render: bool) -> Result<(Observation, Option<Frame>), SimError> {
        self.task_or_err()?;
        let reply: ResetReply = self.call(&Request::Reset { seed, render })?;
        let obs = observations(&reply.obs, 1, "obs")?[0];
        let frame = match reply.frame {
            Some(f) => self.frame_of(f, "frame")?.pop(),
            None => None,
        };
        Ok((obs, frame))
    }

    fn step(&mut self, actions: &[Action], render: RenderWhen) -> Result<StepOutcome, SimError> {
        let n = actions.len();
        let flat: Vec<f32> = actions.iter().flatten().copied().collect();
        let reply: StepReply = self.call(&Request::Step {
            actions: NdArray::from_f32(vec![n, ACTION_DIM], &flat),
            render: render.wire_name(),
        })?;
        let obs = observations(&reply.obs, n, "obs")?;
        let reward = reply
            .reward
            .to_f64("reward")
            .map_err(|m| protocol("step", m))?;
        let success = flags(reply.success, n, "success")?;
        let frames = match reply.frames {
            Some(f) => self.frame_of(f, "frames")?,
            None => Vec::new(),
        };
        Ok(StepOutcome {
            obs,
            reward,
            success,
            truncated: reply.truncated,
            frames,
        })
    }

    fn render(&mut self) -> Result<Frame, SimError> {
        let reply: FrameReply = self.call(&Request::Render)?;
        self.frame_of(reply.frame, "frame")?
            .pop()
            .ok_or_else(|| protocol("render", "empty frame"))
    }

    fn expert_action(&mut self) -> Result<Action, SimError> {
        let reply: ActionReply = self.call(&Request::ExpertAction)?;
        let a = reply
            .action
            .to_f32("action")
            .map_err(|m| protocol("expert_action", m))?;
        a.try_into()
            .map_err(|_| protocol("expert_action", "expected 4 values"))
    }

    fn save_state(&mut self) -> Result<SimState, SimError> {
        let reply: StateReply = self.call(&Request::GetState)?;
        Ok(SimState(reply.state))
    }

    fn restore_state(&mut self, state: &SimState) -> Result<Observation, SimError> {
        let reply: ObsReply = self.call(&Request::SetState { state: &state.0 })?;
        Ok(observations(&reply.obs, 1, "obs")?[0])
    }

    fn branch(
        &mut self,
        candidates: &[Action],
        steps: usize,
        with_success: bool,
    ) -> Result<BranchOutcome, SimError> {
        assert!(
            steps > 0 && candidates.len().is_multiple_of(steps),
            "branch: {} actions are not whole candidates of {steps} steps",
            candidates.len()
        );
        let n = candidates.len() / steps;
        let flat: Vec<f32> = candidates.iter().flatten().copied().collect();
        let reply: BranchReply = self.call(&Request::Branch {
            actions: NdArray::from_f32(vec![n, steps, ACTION_DIM], &flat),
            success: with_success,
        })?;
        reply
            .states
            .expect_shape("states", &[n, steps, STATE_DIM])
            .map_err(|m| protocol("branch", m))?;
        let values = reply
            .states
            .to_f64("states")
            .map_err(|m| protocol("branch", m))?;
        let states = values
            .chunks_exact(STATE_DIM)
            .map(|c| c.try_into().expect("7 values"))
            .collect();
        let success = match reply.success {
            Some(s) => Some(flags(s, n * steps, "success")?),
            None => None,
        };
        Ok(BranchOutcome {
            candidates: n,
            steps,
            states,
            success,
            worker_seconds: reply.seconds,
        })
    }
}

impl Drop for MetaWorld {
    fn drop(&mut self) {
        self.process.kill();
    }
}

impl Process {
    fn start(python: &PythonEnv) -> Result<Process, SimError> {
        if !python.python.exists() {
            return Err(SimError::MissingPython {
                python: python.python.clone(),
            });
        }
        let mut child = python
            .worker_command()
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| SimError::Spawn {
                program: python.python.display().to_string(),
                source,
            })?;
        let stdin = BufWriter::new(child.stdin.take().expect("piped stdin"));
        let stdout = BufReader::new(child.stdout.take().expect("piped stdout"));
        let stderr = child.stderr.take().expect("piped stderr");
        let stderr_tail = Arc::new(Mutex::new(VecDeque::new()));
        let tail = Arc::clone(&stderr_tail);
        let pid = child.id();
        let stderr_thread = std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                tracing::debug!(target: "plannable_sim::worker", pid, "{line}");
                let mut tail = tail.lock().expect("stderr tail lock");
                if tail.len() == STDERR_TAIL_LINES {
                    tail.pop_front();
                }
                tail.push_back(line);
            }
        });
        Ok(Process {
            child,
            stdin,
            stdout,
            stderr_tail,
            stderr_thread: Some(stderr_thread),
        })
    }

    /// Sends one request and reads its reply; a broken pipe becomes
    /// [`SimError::WorkerDied`] with the worker's stderr.
    fn call<T: DeserializeOwned>(
        &mut self,
        request: &Request,
        task: Option<&str>,
    ) -> Result<T, SimError> {
        let op = request.op();
        let payload = rmp_serde::to_vec_named(request).map_err(|e| protocol(op, e.to_string()))?;
        let reply = write_frame(&mut self.stdin, &payload)
            .and_then(|()| read_frame(&mut self.stdout))
            .map_err(|_| self.death(task))?;
        let status: Status = rmp_serde::from_slice(&reply)
            .map_err(|e| protocol(op, format!("unreadable reply: {e}")))?;
        if !status.ok {
            let message = status.error.unwrap_or_else(|| "no message".into());
            return Err(match status.kind.as_deref() {
                Some("import") => {
                    self.wait_briefly();
                    SimError::MissingPackage(message)
                }
                Some("env") => SimError::Env {
                    op: op.to_string(),
                    task: task.unwrap_or("(no task)").to_string(),
                    message,
                },
                _ => protocol(op, message),
            });
        }
        rmp_serde::from_slice(&reply).map_err(|e| protocol(op, format!("unexpected reply: {e}")))
    }

    /// The error for a worker whose pipes broke: waits for it to end, then
    /// collects its exit status and the tail of its stderr.
    fn death(&mut self, task: Option<&str>) -> SimError {
        let status = self.wait_briefly();
        let stderr = self
            .stderr_tail
            .lock()
            .map(|t| t.iter().cloned().collect::<Vec<_>>().join("\n"))
            .unwrap_or_default();
        SimError::WorkerDied {
            pid: self.child.id(),
            task: task.map(str::to_string),
            status,
            stderr: if stderr.is_empty() {
                "(nothing)".into()
            } else {
                stderr
            },
        }
    }

    /// Waits up to two seconds for the process to end (killing it after
    /// that), drains its stderr, and describes how it ended.
    fn wait_briefly(&mut self) -> String {
        let mut status = None;
        for _ in 0..200 {
            if let Ok(Some(s)) = self.child.try_wait() {
                status = Some(s);
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        if status.is_none() {
            let _ = self.child.kill();
            status = self.child.wait().ok();
        }
        if let Some(t) = self.stderr_thread.take() {
            let _ = t.join();
        }
        describe_exit(status)
    }

    fn kill(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn describe_exit(status: Option<std::process::ExitStatus>) -> String {
    use std::os::unix::process::ExitStatusExt;
    match status {
        Some(s) => match (s.code(), s.signal()) {
            (Some(c), _) => format!("with exit status {c}"),
            (None, Some(sig)) => format!("by signal {sig}"),
            _ => "for an unknown reason".into(),
        },
        None => "and could not be waited for".into(),
    }
}

fn is_gl_failure(message: &str) -> bool {
    ["EGL", "OpenGL", "gladLoadGL", "GL context"]
        .iter()
        .any(|k| message.contains(k))
}

fn protocol(op: &str, message: impl Into<String>) -> SimError {
    SimError::Protocol {
        op: op.to_string(),
        message: message.into(),
    }
}

fn observations(array: &NdArray, n: usize, field: &str) -> Result<Vec<Observation>, SimError> {
    let values = array.to_f64(field).map_err(|m| protocol(field, m))?;
    if values.len() != n * OBS_DIM {
        return Err(protocol(
            field,
            format!(
                "expected {n} observations of {OBS_DIM} values, got {} values",
                values.len()
            ),
        ));
    }
    Ok(values
        .chunks_exact(OBS_DIM)
        .map(|c| Observation(c.try_into().expect("39 values")))
        .collect())
}

fn flags(array: NdArray, n: usize, field: &str) -> Result<Vec<bool>, SimError> {
    let bytes = array.into_u8(field).map_err(|m| protocol(field, m))?;
    if bytes.len() != n {
        return Err(protocol(
            field,
            format!("expected {n} flags, got {}", bytes.len()),
        ));
    }
    Ok(bytes.into_iter().map(|b| b != 0).collect())
}

#[cfg(test)]
#[path = "../../plannable-core/tests/support/outside_bytes.rs"]
mod outside_bytes;

/// The worker's replies are bytes from another process: framing and decoding
/// return an error or a value for any bytes, and never panic, hang or
/// allocate what a length prefix announces before the bytes arrive. Cases
/// per property: `PROPTEST_CASES` or 2,000 (docs/architecture.md, "Parsers
/// of outside bytes").
#[cfg(test)]
mod parsers_survive_any_bytes {
    use super::*;
    use proptest::prelude::*;

    #[derive(Serialize)]
    struct StepOut {
        ok: bool,
        obs: NdArray,
        reward: NdArray,
        success: NdArray,
        truncated: bool,
        frames: Option<NdArray>,
    }

    #[derive(Serialize)]
    struct BranchOut {
        ok: bool,
        states: NdArray,
        success: Option<NdArray>,
        seconds: f64,
    }

    fn step_reply() -> Vec<u8> {
        let n = 2;
        rmp_serde::to_vec_named(&StepOut {
            ok: true,
            obs: NdArray {
                dtype: "f8".into(),
                shape: vec![n, OBS_DIM],
                data: vec![0x3f; n * OBS_DIM * 8],
            },
            reward: NdArray {
                dtype: "f8".into(),
                shape: vec![n],
                data: vec![0; n * 8],
            },
            success: NdArray {
                dtype: "u1".into(),
                shape: vec![n],
                data: vec![0, 1],
            },
            truncated: false,
            frames: Some(NdArray {
                dtype: "u1".into(),
                shape: vec![n, 2, 2, 3],
                data: vec![9; n * 12],
            }),
        })
        .unwrap()
    }

    fn branch_reply() -> Vec<u8> {
        let (n, steps) = (2, 3);
        rmp_serde::to_vec_named(&BranchOut {
            ok: true,
            states: NdArray {
                dtype: "f8".into(),
                shape: vec![n, steps, STATE_DIM],
                data: vec![0; n * steps * STATE_DIM * 8],
            },
            success: Some(NdArray {
                dtype: "u1".into(),
                shape: vec![n, steps],
                data: vec![1; n * steps],
            }),
            seconds: 0.5,
        })
        .unwrap()
    }

    fn hello_reply() -> Vec<u8> {
        rmp_serde::to_vec_named(&WorkerInfo {
            protocol: PROTOCOL_VERSION,
            python: "3.11".into(),
            numpy: "2.0".into(),
            mujoco: "3.1".into(),
            metaworld: "3.0".into(),
            gymnasium: "1.0".into(),
            gl: "egl".into(),
        })
        .unwrap()
    }

    /// Decodes `payload` as every reply the client reads, checking arrays as
    /// the client does; any result but a panic passes.
    fn decode_every_reply(payload: &[u8]) {
        let _ = rmp_serde::from_slice::<Status>(payload);
        let _ = rmp_serde::from_slice::<WorkerInfo>(payload);
        let _ = rmp_serde::from_slice::<TasksReply>(payload);
        let _ = rmp_serde::from_slice::<MakeReply>(payload);
        let _ = rmp_serde::from_slice::<StateReply>(payload);
        let _ = rmp_serde::from_slice::<BenchReply>(payload);
        let _ = rmp_serde::from_slice::<Empty>(payload);
        if let Ok(r) = rmp_serde::from_slice::<ResetReply>(payload) {
            let _ = observations(&r.obs, 1, "obs");
            let _ = r.frame.map(|f| f.into_u8("frame"));
        }
        if let Ok(r) = rmp_serde::from_slice::<StepReply>(payload) {
            let _ = observations(&r.obs, 2, "obs");
            let _ = r.reward.to_f64("reward");
            let _ = flags(r.success, 2, "success");
            let _ = r.frames.map(|f| f.into_u8("frames"));
        }
        if let Ok(r) = rmp_serde::from_slice::<BranchReply>(payload) {
            let _ = r.states.expect_shape("states", &[2, 3, STATE_DIM]);
            let _ = r.states.to_f64("states");
            let _ = r.success.map(|s| flags(s, 6, "success"));
        }
        if let Ok(r) = rmp_serde::from_slice::<ActionReply>(payload) {
            let _ = r.action.to_f32("action");
        }
        if let Ok(r) = rmp_serde::from_slice::<FrameReply>(payload) {
            let _ = r.frame.is_empty();
        }
    }

    /// Reads frames off `stream` until it ends or fails, decoding each.
    fn read_stream(stream: &[u8]) {
        let mut r = stream;
        while let Ok(payload) = read_frame(&mut r) {
            decode_every_reply(&payload);
        }
    }

    fn framed(payload: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        write_frame(&mut out, payload).unwrap();
        out
    }

    proptest! {
        #![proptest_config(super::outside_bytes::config())]

        #[test]
        fn reply_frames_of_any_bytes_are_read_or_refused(
            stream in prop_oneof![
                outside_bytes::around(framed(&step_reply())),
                outside_bytes::around([framed(&hello_reply()), framed(&branch_reply())].concat()),
            ]
        ) {
            read_stream(&stream);
        }

        #[test]
        fn reply_payloads_of_any_bytes_are_decoded_or_refused(
            payload in prop_oneof![
                outside_bytes::around(step_reply()),
                outside_bytes::around(branch_reply()),
                outside_bytes::around(hello_reply()),
            ]
        ) {
            decode_every_reply(&payload);
        }

        #[test]
        fn a_length_prefix_past_the_bytes_sent_is_an_error(
            len in prop_oneof![Just(u32::MAX), Just(1u32 << 30), Just((1u32 << 30) + 1), any::<u32>()],
            body in outside_bytes::any_bytes(64),
        ) {
            let stream = [len.to_le_bytes().to_vec(), body.clone()].concat();
            let result = read_frame(&mut stream.as_slice());
            if (len as usize) <= body.len() {
                prop_assert_eq!(result.unwrap(), &body[..len as usize]);
            } else {
                prop_assert!(result.is_err());
            }
        }
    }

    #[test]
    fn a_4_gib_length_prefix_is_an_error_not_an_allocation() {
        let stream = u32::MAX.to_le_bytes();
        let err = read_frame(&mut stream.as_slice()).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::InvalidData);
        assert!(err.to_string().contains("limit"), "{err}");
        // Under the limit, only what arrives is held: 1 GiB announced, 3 bytes sent.
        let stream = [(1u32 << 30).to_le_bytes().to_vec(), vec![1, 2, 3]].concat();
        let err = read_frame(&mut stream.as_slice()).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::UnexpectedEof);
        assert!(err.to_string().contains("ended after 3"), "{err}");
    }

    #[test]
    fn a_shape_whose_size_overflows_matches_no_data() {
        let a = NdArray {
            dtype: "f8".into(),
            shape: vec![1 << 62, 1 << 62, 0],
            data: vec![],
        };
        assert_eq!(a.to_f64("obs").unwrap(), Vec::<f64>::new(), "0 elements");
        let a = NdArray {
            dtype: "f8".into(),
            shape: vec![1 << 62, 1 << 62],
            data: vec![],
        };
        assert_eq!(a.len(), usize::MAX);
        let err = a.to_f64("obs").unwrap_err();
        assert!(err.contains("more than fit in memory"), "{err}");
    }

    #[test]
    fn the_examples_are_valid() {
        let r: StepReply = rmp_serde::from_slice(&step_reply()).unwrap();
        assert_eq!(observations(&r.obs, 2, "obs").unwrap().len(), 2);
        let r: BranchReply = rmp_serde::from_slice(&branch_reply()).unwrap();
        assert_eq!(r.states.to_f64("states").unwrap().len(), 42);
        let mut s = framed(&hello_reply());
        s.extend(framed(b""));
        let mut r = s.as_slice();
        let info: WorkerInfo = rmp_serde::from_slice(&read_frame(&mut r).unwrap()).unwrap();
        assert_eq!(info.protocol, PROTOCOL_VERSION);
    }
}
