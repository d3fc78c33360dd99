//! The real Meta-World through the worker protocol: seeding, bit-exact
//! save/restore on every task of PROTOCOL.md section 2, branch rollouts, and
//! what happens when a worker dies or its packages are missing.

use plannable_sim::tasks::{parse_task_list, ALL_TASKS};
use plannable_sim::{
    Action, Env, MetaWorld, Observation, Pool, PoolItem, PythonEnv, RenderSettings, RenderWhen,
    SimError, Task,
};
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicUsize, Ordering};

fn python() -> PythonEnv {
    PythonEnv::discover(None).expect("the project virtualenv (make setup)")
}

fn open(task: &str) -> MetaWorld {
    MetaWorld::open(&python(), Task::parse(task).unwrap(), None).unwrap()
}

/// `n` expert steps, returning the actions taken and the observations after them.
fn expert_steps(env: &mut MetaWorld, n: usize) -> (Vec<Action>, Vec<Observation>) {
    let mut actions = Vec::new();
    let mut obs = Vec::new();
    for _ in 0..n {
        let a = env.expert_action().unwrap();
        let out = env.step(&[a], RenderWhen::Never).unwrap();
        actions.push(a);
        obs.push(out.obs[0]);
    }
    (actions, obs)
}

#[test]
fn worker_speaks_the_protocol_and_lists_the_installed_tasks() {
    let mut env = MetaWorld::spawn(&python()).unwrap();
    assert_eq!(env.info().protocol, plannable_sim::wire::PROTOCOL_VERSION);
    assert!(env.info().metaworld.starts_with("3."), "{:?}", env.info());
    let installed = env.installed_tasks().unwrap();
    assert_eq!(installed, ALL_TASKS.map(String::from).to_vec());
    env.close().unwrap();
}

#[test]
fn an_episode_seed_always_gives_the_same_initial_state() {
    for task in ["door-open", "pick-place", "push"] {
        let mut a = open(task);
        let mut b = open(task);
        let (first, _) = a.reset(10_000, false).unwrap();
        expert_steps(&mut a, 5);
        let (again, _) = a.reset(10_000, false).unwrap();
        let (other_worker, _) = b.reset(10_000, false).unwrap();
        let (next_seed, _) = b.reset(10_001, false).unwrap();
        assert!(
            first.bit_eq(&again),
            "{task}: reset after an episode differs"
        );
        assert!(
            first.bit_eq(&other_worker),
            "{task}: another worker differs"
        );
        assert!(!first.bit_eq(&next_seed), "{task}: seed 10001 equals 10000");
    }
}

struct TaskItem(Task);

impl PoolItem for TaskItem {
    fn task(&self) -> Task {
        self.0
    }
}

/// Replays 15 expert actions after restoring a snapshot taken 20 steps into an
/// episode, on all 24 protocol tasks (two workers in parallel), and compares
/// the observations bit for bit.
#[test]
fn restoring_a_snapshot_replays_bit_exactly_on_every_protocol_task() {
    let tasks = parse_task_list("protocol24").unwrap();
    let pool = Pool::new(python(), None, 2);
    let mut checked = Vec::new();
    pool.run(
        tasks.into_iter().map(TaskItem).collect(),
        |env, _| {
            env.reset(10_000, false)?;
            expert_steps(env, 20);
            let snapshot = env.save_state()?;
            let (actions, first_pass) = expert_steps(env, 15);
            env.restore_state(&snapshot)?;
            let replay = env.step(&actions, RenderWhen::Never)?;
            Ok(first_pass.iter().zip(&replay.obs).all(|(a, b)| a.bit_eq(b)))
        },
        |_, item, result: Result<bool, SimError>| {
            checked.push((item.0, result.unwrap()));
            ControlFlow::Continue(())
        },
    );
    assert_eq!(checked.len(), 24);
    let broken: Vec<_> = checked.iter().filter(|(_, ok)| !ok).collect();
    assert!(broken.is_empty(), "replay differs on {broken:?}");
}

#[test]
fn branch_rollouts_equal_real_stepping_and_leave_the_env_unchanged() {
    for task in ["door-open", "pick-place"] {
        let mut env = open(task);
        env.reset(10_003, false).unwrap();
        expert_steps(&mut env, 10);
        let steps = 6;
        let candidates: Vec<Action> = (0..3 * steps)
            .map(|i| {
                let x = (i as f32 * 0.37).sin();
                [x, -x, 0.5 * x, if i % 2 == 0 { 1.0 } else { -1.0 }]
            })
            .collect();
        let before = env.save_state().unwrap();
        for with_success in [false, true] {
            let out = env.branch(&candidates, steps, with_success).unwrap();
            assert_eq!(out.candidates, 3);
            assert_eq!(out.success.is_some(), with_success);
            for c in 0..3 {
                env.restore_state(&before).unwrap();
                let real = env
                    .step(&candidates[c * steps..(c + 1) * steps], RenderWhen::Never)
                    .unwrap();
                let real_states: Vec<_> = real.obs.iter().map(|o| o.state7()).collect();
                let same = out
                    .candidate(c)
                    .iter()
                    .zip(&real_states)
                    .all(|(a, b)| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()));
                assert!(
                    same,
                    "{task} candidate {c}: branch states differ from stepping"
                );
            }
            env.restore_state(&before).unwrap();
        }
        // After a branch, the env continues exactly as if none had happened.
        let probe = [[0.3, 0.2, -0.1, 1.0f32]];
        let direct = env.step(&probe, RenderWhen::Never).unwrap();
        env.restore_state(&before).unwrap();
        env.branch(&candidates, steps, false).unwrap();
        let after_branch = env.step(&probe, RenderWhen::Never).unwrap();
        assert!(direct.obs[0].bit_eq(&after_branch.obs[0]), "{task}");
    }
}

#[test]
fn frames_are_upright_256_rgb() {
    let mut env = MetaWorld::open(
        &python(),
        Task::parse("reach").unwrap(),
        Some(&RenderSettings::default()),
    )
    .unwrap();
    let applied = env.applied_render().unwrap().clone();
    assert!(applied.fast && !applied.shadows && !applied.reflections);
    assert_eq!(applied.flip, "both");
    let (_, frame) = env.reset(10_000, true).unwrap();
    let frame = frame.unwrap();
    assert_eq!(
        (frame.width, frame.height, frame.rgb.len()),
        (256, 256, 256 * 256 * 3)
    );
    let out = env
        .step(&[[0.0; 4], [1.0, 0.0, 0.0, 0.0]], RenderWhen::Every)
        .unwrap();
    assert_eq!(out.frames.len(), 2);
    assert_ne!(
        out.frames[1].rgb, frame.rgb,
        "moving the arm changes the frame"
    );
}

#[test]
fn a_killed_worker_is_an_error_with_its_stderr() {
    let mut env = open("reach");
    env.reset(10_000, false).unwrap();
    let status = std::process::Command::new("kill")
        .args(["-9", &env.pid().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let err = env.step(&[[0.0; 4]], RenderWhen::Never).unwrap_err();
    match &err {
        SimError::WorkerDied { status, task, .. } => {
            assert_eq!(status, "by signal 9");
            assert_eq!(task.as_deref(), Some("reach"));
        }
        other => panic!("expected WorkerDied, got {other}"),
    }
    assert!(err.to_string().contains("stderr"), "{err}");
}

#[test]
fn the_pool_retries_an_episode_once_when_its_worker_dies() {
    let pool = Pool::new(python(), None, 1);
    let attempts = AtomicUsize::new(0);
    let mut results = Vec::new();
    pool.run(
        vec![TaskItem(Task::parse("reach").unwrap())],
        |env, _| {
            env.reset(10_000, false)?;
            if attempts.fetch_add(1, Ordering::SeqCst) == 0 {
                std::process::Command::new("kill")
                    .args(["-9", &env.pid().to_string()])
                    .status()
                    .unwrap();
            }
            env.step(&[[0.0; 4]], RenderWhen::Never)
        },
        |_, _, r| {
            results.push(r);
            ControlFlow::Continue(())
        },
    );
    assert_eq!(attempts.load(Ordering::SeqCst), 2);
    assert!(results.pop().unwrap().is_ok());
}

#[test]
fn a_virtualenv_without_metaworld_is_named_with_the_fix() {
    // A "virtualenv" whose python is the machine's bare interpreter, which has
    // no Meta-World: the worker must say so instead of hanging or crashing.
    let bare = ["/usr/bin/python3", "/usr/local/bin/python3"]
        .into_iter()
        .find(|p| {
            std::process::Command::new(p)
                .args(["-c", "import metaworld"])
                .stderr(std::process::Stdio::null())
                .status()
                .map(|s| !s.success())
                .unwrap_or(false)
        })
        .expect("a system python3 without metaworld");
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("bin")).unwrap();
    std::os::unix::fs::symlink(bare, dir.path().join("bin/python")).unwrap();
    let py = PythonEnv::discover(Some(dir.path())).unwrap();
    let err = MetaWorld::spawn(&py).err().expect("spawn must fail");
    let msg = err.to_string();
    assert!(matches!(err, SimError::MissingPackage(_)), "{msg}");
    assert!(
        msg.contains("not installed") && msg.contains("make setup"),
        "{msg}"
    );
}
