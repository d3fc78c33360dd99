//! The perfect-perception control through the binary, on the real
//! Meta-World: a tiny reach collection encoded as privileged state, a small
//! predictor trained on it, and the learned state critic in closed loop
//! against the untrained control of the same shape. The episodes' traces are
//! checked against a replay of their recorded actions.

use plannable_plan::closed_loop::record_demonstration;
use plannable_plan::targets::euclidean;
use plannable_results::episodes::read_records;
use plannable_results::EpisodeRecord;
use plannable_sim::{Env, MetaWorld, PythonEnv, Task};
use std::path::Path;

mod common;
use common::{ok, plannable, train_tiny};

/// Collect (6 expert + 6 random reach episodes), encode as `state`, train a
/// small predictor; returns the checkpoint folder.
fn state_checkpoint(dir: &Path) -> String {
    let p = |n: &str| dir.join(n).display().to_string();
    ok(plannable().args([
        "collect",
        "--tasks",
        "reach",
        "--mode",
        "expert,random",
        "--episodes",
        "6",
        "--random-episodes",
        "6",
        "--seed-base",
        "0",
        "--out",
        &p("ds"),
    ]));
    let encoded = ok(plannable().args([
        "encode",
        "--encoder",
        "state",
        "--dataset",
        &p("ds"),
        "--out",
        &p("latents"),
    ]));
    assert!(
        String::from_utf8_lossy(&encoded.stderr).contains("privileged state"),
        "the encode stage names the control as privileged state"
    );
    train_tiny(&dir.join("latents"), &dir.join("model"), &["--epochs", "8"]);
    p("model")
}

fn plan(checkpoint: &str, out: &Path) -> Vec<EpisodeRecord> {
    ok(plannable().args([
        "plan",
        "--critic",
        "model",
        "--checkpoint",
        checkpoint,
        "--tasks",
        "reach",
        "--episodes",
        "2",
        "--jobs",
        "1",
        "--threads",
        "1",
        "--out",
        &out.display().to_string(),
    ]));
    read_records(out).unwrap()
}

/// The 7-d states at every decision of `record`, replayed from its seed.
fn replayed_states(env: &mut MetaWorld, record: &EpisodeRecord) -> Vec<[f64; 7]> {
    let (mut obs, _) = env.reset(record.seed, false).unwrap();
    let mut states = vec![obs.state7()];
    for pair in record.outcome.actions.chunks(2) {
        obs = *env
            .step(pair, plannable_sim::RenderWhen::Never)
            .unwrap()
            .obs
            .last()
            .unwrap();
        states.push(obs.state7());
    }
    states
}

#[test]
fn a_learned_state_critic_beats_the_untrained_control_and_its_trace_replays() {
    let dir = tempfile::tempdir().unwrap();
    let model = state_checkpoint(dir.path());
    let trained = plan(&model, &dir.path().join("trained.jsonl"));
    let untrained = plan(
        &format!("random-init:{model}"),
        &dir.path().join("untrained.jsonl"),
    );
    let solved = |r: &[EpisodeRecord]| r.iter().filter(|r| r.outcome.success).count();
    assert!(
        solved(&trained) > solved(&untrained),
        "the trained state critic solves {} of 2 reach episodes, the untrained control {}",
        solved(&trained),
        solved(&untrained)
    );

    let python = PythonEnv::discover(None).unwrap();
    let mut env = MetaWorld::open(&python, Task::parse("reach").unwrap(), None).unwrap();
    for record in trained.iter().chain(&untrained) {
        let o = &record.outcome;
        assert_eq!(o.trace.len(), o.decisions, "one trace entry per decision");
        let demo = record_demonstration(
            &mut env,
            Task::parse("reach").unwrap(),
            record.seed,
            200,
            false,
        )
        .unwrap();
        let goal = *demo.states().last().unwrap();
        let states = replayed_states(&mut env, record);
        // MuJoCo's warm start carries a last-bit difference across resets,
        // so the replay agrees to 1e-9, not to the bit.
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9;
        for (t, step) in o.trace.iter().enumerate() {
            let replayed = euclidean(&states[t], &goal);
            assert!(
                close(step.distance_to_goal, replayed),
                "step {t}: {} vs {replayed}",
                step.distance_to_goal
            );
            assert!(step.distance_to_target >= 0.0 && step.score.is_finite());
            let nearest = step.localised.expect("subgoals are localised");
            assert_eq!(step.target, (nearest + 5).min(demo.points.len() - 1));
        }
        let last = *states.last().unwrap();
        let final_distance = o.final_distance_to_goal.expect("a finished episode");
        assert!(close(final_distance, euclidean(&last, &goal)));
    }
    env.close().unwrap();
}
