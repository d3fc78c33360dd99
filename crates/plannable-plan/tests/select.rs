//! Selection picks the proposal its critic ranks best: with the simulator
//! as the critic (real Meta-World) and one proposal known to reach the
//! target, the executed block is that proposal's first.

use plannable_plan::cem::Critic;
use plannable_plan::select::{ProposalMode, ProposalSearch, Proposer, Search, SELECT_BLOCKS};
use plannable_plan::sim_critic::SimCritic;
use plannable_policy::{
    Chunk, NoiseOrigin, PolicyIdentity, PolicyObservation, ProposalError, ProposalSource,
};
use plannable_sim::{Env, MetaWorld, PythonEnv, Task};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Scripted proposals, not a policy: chunks of constant actions in fixed
/// directions, so that which one reaches a target is known. (A real policy
/// proposes noisy chunks; the test needs one known to be best.)
struct Directions(Vec<[f32; 4]>);

impl ProposalSource for Directions {
    fn needs_image(&self) -> bool {
        false
    }
    fn noise_shape(&self) -> Option<(usize, usize)> {
        None
    }
    fn propose(
        &mut self,
        _obs: &PolicyObservation<'_>,
        count: usize,
        _noise: Option<&[Vec<f32>]>,
    ) -> Result<Vec<Chunk>, ProposalError> {
        assert_eq!(count, self.0.len());
        Ok(self.0.iter().map(|a| a.repeat(12)).collect())
    }
    fn identity(&self) -> PolicyIdentity {
        PolicyIdentity {
            source: "scripted directions".into(),
            kind: "test".into(),
            weights_sha256: None,
            metadata: None,
            noise: NoiseOrigin::Server,
            horizon: Some(12),
        }
    }
}

#[test]
fn selection_executes_the_proposal_the_simulator_critic_ranks_best() {
    let python = PythonEnv::discover(None).expect("the project virtualenv (make setup)");
    let task = Task::parse("reach").unwrap();
    let mut env = MetaWorld::open(&python, task, None).unwrap();
    let (obs, _) = env.reset(10_000, false).unwrap();
    let directions = vec![
        [1.0, 0.0, 0.0, -1.0],
        [-1.0, 0.0, 0.0, -1.0],
        [0.0, 1.0, 0.0, -1.0],
        [0.0, -1.0, 0.0, -1.0],
        [0.0, 0.0, 1.0, -1.0],
    ];
    for best in [2, 4, 1] {
        // The target: where the `best` direction's ten actions end.
        let steps = SELECT_BLOCKS * 2;
        let actions: Vec<[f32; 4]> = vec![directions[best]; steps];
        let target = *env
            .branch(&actions, steps, false)
            .unwrap()
            .candidate(0)
            .last()
            .unwrap();
        let source = Box::new(Directions(directions.clone()));
        let proposer = Proposer::new(source, 1.0, ChaCha8Rng::seed_from_u64(0), task);
        let mode = ProposalMode::Select {
            count: directions.len(),
        };
        let mut search = Search::Proposals(Box::new(ProposalSearch::new(proposer, mode, 1)));
        let mut critic = SimCritic::new(&mut env, target);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let decision = search
            .decide(&mut critic, &mut rng, &obs)
            .unwrap_or_else(|_| panic!());
        assert_eq!(decision.proposal, Some(best));
        assert_eq!(decision.block[..4], directions[best]);
        assert_eq!(decision.block[4..], directions[best]);
        // Its score is the critic's for that candidate, and the lowest.
        let mut critic = SimCritic::new(&mut env, target);
        let all: Vec<f32> = directions.iter().flat_map(|a| a.repeat(steps)).collect();
        let scores = critic.score(&all, SELECT_BLOCKS).unwrap();
        assert_eq!(decision.best_score, scores[best]);
        assert!(scores
            .iter()
            .enumerate()
            .all(|(i, s)| i == best || *s > scores[best]));
    }
}
