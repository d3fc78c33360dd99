//! Exit codes and error text: 2 for a usage or input error (a bad flag, an
//! unknown task, a missing or mismatched file), 1 for a runtime failure.

use plannable_encoders::stage::EncodeStageError;
use plannable_encoders::zoo::ZooError;
use plannable_encoders::TokenSpecError;
use plannable_model::device::DeviceError;
use plannable_plan::run::PlanError;
use plannable_results::ResultsError;
use plannable_sim::SimError;

/// A mistake in what the user asked for; exits with status 2.
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// The exit status for an error.
pub fn code(err: &anyhow::Error) -> i32 {
    for cause in err.chain() {
        if cause.is::<UsageError>() {
            return 2;
        }
        if let Some(e) = cause.downcast_ref::<SimError>() {
            return sim_code(e);
        }
        if let Some(e) = cause.downcast_ref::<plannable_collect::CollectError>() {
            return input_or_runtime(e.is_input_error());
        }
        if let Some(e) = cause.downcast_ref::<plannable_data::lerobot::DatasetError>() {
            return input_or_runtime(e.is_input_error());
        }
        if let Some(e) = cause.downcast_ref::<ResultsError>() {
            return input_or_runtime(e.is_input_error());
        }
        if let Some(e) = cause.downcast_ref::<plannable_model::TrainError>() {
            return input_or_runtime(e.is_input_error());
        }
        if let Some(e) = cause.downcast_ref::<plannable_eval::world_model::DiagError>() {
            return input_or_runtime(e.is_input_error());
        }
        if let Some(e) = cause.downcast_ref::<plannable_data::latents::LatentError>() {
            return input_or_runtime(e.is_input_error());
        }
        if let Some(e) = cause.downcast_ref::<EncodeStageError>() {
            return input_or_runtime(e.is_input_error());
        }
        if let Some(e) = cause.downcast_ref::<ZooError>() {
            return input_or_runtime(!matches!(e, ZooError::Hash { .. }));
        }
        if cause.is::<TokenSpecError>() || cause.is::<DeviceError>() {
            return 2;
        }
        if let Some(e) = cause.downcast_ref::<PlanError>() {
            return match e {
                PlanError::Sim(e) => sim_code(e),
                PlanError::Results(e) => input_or_runtime(e.is_input_error()),
            };
        }
    }
    1
}

fn input_or_runtime(input: bool) -> i32 {
    if input {
        2
    } else {
        1
    }
}

fn sim_code(e: &SimError) -> i32 {
    input_or_runtime(matches!(
        e,
        SimError::UnknownTask { .. }
            | SimError::EmptyTaskList(_)
            | SimError::MissingPython { .. }
            | SimError::MissingPackage(_)
            | SimError::ProtocolVersion { .. }
    ))
}

/// The error and its causes as one message (`outer: inner: innermost`),
/// without repeating a cause that the outer text already contains.
pub fn describe(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let s = cause.to_string();
        if !text.contains(&s) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&s);
        }
    }
    text
}
