//! A policy server as a proposal source: `--policy ws://HOST:PORT` speaks
//! openpi's websocket protocol (a real pi0 server, or `plannable
//! serve-policy`). One request per proposal. Where the server's metadata
//! announces a `noise_shape` (the built-in policy's server does; openpi's
//! stock server does not), each request carries its proposal's noise, drawn
//! by the planner; otherwise the server draws its own and the temperature
//! stays 1. A lost connection is re-opened once per request.

use crate::instructions::instruction;
use crate::proposals::{Chunk, NoiseOrigin, PolicyIdentity, PolicyObservation, ProposalSource};
use crate::source::ProposalError;
use crate::wire::{reply_chunk, request, resize_for_policy, ObservationKeys};
use plannable_openpi::msgpack_numpy::map_get;
use plannable_openpi::{Client, ClientError};

use rmpv::Value;
use std::time::Duration;

/// How to reach a policy server.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RemoteSpec {
    /// `ws://HOST:PORT`.
    pub url: String,
    /// The request's keys.
    pub keys: ObservationKeys,
    /// The longest wait for a connection or a reply.
    pub timeout: Duration,
}

/// A connected policy server.
pub struct RemotePolicy {
    client: Client,
    spec: RemoteSpec,
    noise_shape: Option<(usize, usize)>,
}

/// `[h, d]` from the metadata's `noise_shape`, if it has one.
fn noise_shape(metadata: &Value) -> Option<(usize, usize)> {
    let shape = map_get(metadata, "noise_shape")?.as_array()?;
    match shape.as_slice() {
        [h, d] => Some((h.as_u64()? as usize, d.as_u64()? as usize)),
        _ => None,
    }
}

/// A msgpack value as JSON, for results files.
fn to_json(value: &Value) -> serde_json::Value {
    match value {
        Value::Nil => serde_json::Value::Null,
        Value::Boolean(b) => (*b).into(),
        Value::Integer(i) => i
            .as_i64()
            .map(Into::into)
            .or_else(|| i.as_u64().map(Into::into))
            .unwrap_or(serde_json::Value::Null),
        Value::F32(f) => f64::from(*f).into(),
        Value::F64(f) => (*f).into(),
        Value::String(s) => s.as_str().unwrap_or_default().into(),
        Value::Binary(b) => format!("<{} bytes>", b.len()).into(),
        Value::Array(items) => items.iter().map(to_json).collect(),
        Value::Map(entries) => entries
            .iter()
            .map(|(k, v)| {
                let key = match k {
                    Value::String(s) => s.as_str().unwrap_or_default().to_string(),
                    Value::Binary(b) => String::from_utf8_lossy(b).into_owned(),
                    other => other.to_string(),
                };
                (key, to_json(v))
            })
            .collect::<serde_json::Map<_, _>>()
            .into(),
        Value::Ext(..) => serde_json::Value::Null,
    }
}

impl RemotePolicy {
    /// Connects to the server (which sends its metadata first).
    pub fn connect(spec: &RemoteSpec) -> Result<RemotePolicy, ClientError> {
        let client = Client::connect(&spec.url, spec.timeout)?;
        let noise_shape = noise_shape(client.metadata());
        Ok(RemotePolicy {
            client,
            spec: spec.clone(),
            noise_shape,
        })
    }

    /// One request, re-opening a lost connection once.
    fn infer(&mut self, request: &Value) -> Result<Value, ProposalError> {
        match self.client.infer(request) {
            Err(e) if e.is_connection_lost() => {
                let lost = |cause| ProposalError::ConnectionLost {
                    url: self.spec.url.clone(),
                    cause,
                };
                self.client.reconnect().map_err(lost)?;
                self.client.infer(request).map_err(lost)
            }
            other => Ok(other?),
        }
    }
}

impl ProposalSource for RemotePolicy {
    fn needs_image(&self) -> bool {
        true
    }

    fn noise_shape(&self) -> Option<(usize, usize)> {
        self.noise_shape
    }

    fn propose(
        &mut self,
        obs: &PolicyObservation<'_>,
        count: usize,
        noise: Option<&[Vec<f32>]>,
    ) -> Result<Vec<Chunk>, ProposalError> {
        let image = obs
            .image
            .map(|i| resize_for_policy(i.rgb, i.width, i.height));
        let prompt = instruction(obs.task).unwrap_or(obs.task);
        (0..count)
            .map(|i| {
                let noise = noise
                    .zip(self.noise_shape)
                    .map(|(n, shape)| (&n[i][..], shape));
                let req = request(&self.spec.keys, image.clone(), &obs.state, prompt, noise);
                let reply = self.infer(&req)?;
                let (chunk, _) = reply_chunk(&reply).map_err(|reason| ProposalError::BadChunk {
                    source_name: self.spec.url.clone(),
                    reason,
                })?;
                Ok(chunk)
            })
            .collect()
    }

    fn identity(&self) -> PolicyIdentity {
        let metadata = to_json(self.client.metadata());
        let kind = metadata
            .get("policy")
            .and_then(|p| p.as_str())
            .unwrap_or("a policy server (openpi protocol)")
            .to_string();
        let horizon = metadata
            .get("action_horizon")
            .and_then(|h| h.as_u64())
            .map(|h| h as usize);
        PolicyIdentity {
            source: self.spec.url.clone(),
            kind,
            weights_sha256: None,
            metadata: Some(metadata),
            noise: if self.noise_shape.is_some() {
                NoiseOrigin::Client
            } else {
                NoiseOrigin::Server
            },
            horizon,
        }
    }
}
