//! How a user names a proposal source (`--policy`), and opening it: a
//! built-in policy folder answers in-process; a `ws://HOST:PORT` URL is a
//! policy server speaking openpi's protocol.

use crate::error::PolicyError;
use crate::proposals::{LocalPolicy, ProposalSource};
use crate::remote::{RemotePolicy, RemoteSpec};
use crate::wire::ObservationKeys;
use std::path::PathBuf;
use std::time::Duration;
use tch::Device;

/// A proposal source's failure, one sentence each.
#[derive(Debug, thiserror::Error)]
pub enum ProposalError {
    /// The built-in policy failed.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The policy server failed or cannot be reached.
    #[error(transparent)]
    Remote(#[from] plannable_openpi::ClientError),
    /// The server went away mid-run and could not be reached again.
    #[error("lost the policy server at {url} mid-run, and connecting again failed")]
    ConnectionLost {
        /// The server.
        url: String,
        /// Why reconnecting failed.
        #[source]
        cause: plannable_openpi::ClientError,
    },
    /// A proposal cannot be used.
    #[error("{source_name} proposed {reason}")]
    BadChunk {
        /// The source.
        source_name: String,
        /// What is wrong with it (what was expected).
        reason: String,
    },
}

impl plannable_core::Classify for ProposalError {
    fn is_input_error(&self) -> bool {
        match self {
            ProposalError::Policy(e) => e.is_input_error(),
            ProposalError::BadChunk { .. } => true,
            ProposalError::ConnectionLost { .. } => false,
            // An unreachable server or a bad URL is the user's to fix; a
            // server failing mid-run is not.
            ProposalError::Remote(e) => matches!(
                e,
                plannable_openpi::ClientError::InvalidUrl(_)
                    | plannable_openpi::ClientError::NotListening { .. }
                    | plannable_openpi::ClientError::Resolve { .. }
            ),
        }
    }
}

/// Where proposals come from, as `--policy` names it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PolicySpec {
    /// A built-in policy folder written by `plannable train-policy`.
    Builtin {
        /// The folder.
        dir: PathBuf,
    },
    /// A policy server speaking openpi's protocol.
    Remote(RemoteSpec),
}

impl PolicySpec {
    /// Reads `--policy`: a `ws://` URL (with the request's `keys` and the
    /// `timeout` of every wait), else a built-in policy folder.
    pub fn parse(text: &str, keys: ObservationKeys, timeout: Duration) -> PolicySpec {
        if text.contains("://") {
            PolicySpec::Remote(RemoteSpec {
                url: text.to_string(),
                keys,
                timeout,
            })
        } else {
            PolicySpec::Builtin {
                dir: PathBuf::from(text),
            }
        }
    }

    /// Whether the source looks at camera images (so frames must be rendered).
    pub fn needs_image(&self) -> bool {
        match self {
            PolicySpec::Builtin { .. } => false,
            PolicySpec::Remote(_) => true,
        }
    }

    /// Opens the source again during a run (once per episode: a fresh
    /// connection or a loaded policy). A server that cannot be reached now
    /// was reachable when the run began, so it is reported as lost (a
    /// failure of the run, not of its settings).
    pub fn reopen(&self) -> Result<Box<dyn ProposalSource>, ProposalError> {
        self.open().map_err(|e| match (self, e) {
            (PolicySpec::Remote(spec), ProposalError::Remote(cause)) => {
                ProposalError::ConnectionLost {
                    url: spec.url.clone(),
                    cause,
                }
            }
            (_, e) => e,
        })
    }

    /// Opens the source.
    pub fn open(&self) -> Result<Box<dyn ProposalSource>, ProposalError> {
        match self {
            PolicySpec::Builtin { dir } => Ok(Box::new(LocalPolicy::open(dir, Device::Cpu)?)),
            PolicySpec::Remote(spec) => Ok(Box::new(RemotePolicy::connect(spec)?)),
        }
    }
}
