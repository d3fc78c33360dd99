//! openpi's policy-server protocol in pure Rust (no libtorch): the
//! msgpack-numpy encoding, a blocking websocket client for openpi policy
//! servers (π0, π0.5, π0-FAST served by `scripts/serve_policy.py`) and a
//! server that lets openpi clients drive a Rust [`server::Policy`].
//!
//! - [`msgpack_numpy`]: [`NdArray`], [`NpScalar`], [`pack`], [`unpack`];
//! - [`endpoint`]: `ws://HOST[:PORT][/PATH]` addresses ([`Endpoint`]);
//! - [`client`]: [`Client`], [`ClientError`], [`health_check`];
//! - [`server`]: [`serve`], [`bind`], [`Policy`], [`ServerLimits`].
//!
//! ```
//! use plannable_openpi::msgpack_numpy::{pack, unpack, NdArray};
//! use rmpv::Value;
//!
//! let state = NdArray::from_f32(vec![2], &[0.5, -1.0]).unwrap();
//! let obs = Value::Map(vec![(Value::from("observation/state"), state.to_value())]);
//! let back = unpack(&pack(&obs)).unwrap();
//! assert_eq!(back, obs);
//! ```

#![deny(missing_docs)]

pub mod client;
pub mod endpoint;
pub mod msgpack_numpy;
pub mod server;

pub use client::{health_check, Client, ClientError};
pub use endpoint::{Endpoint, EndpointError, DEFAULT_PORT};
pub use msgpack_numpy::{map_get, pack, unpack, CodecError, NdArray, NpScalar};
pub use server::{bind, serve, Policy, ServerLimits};
