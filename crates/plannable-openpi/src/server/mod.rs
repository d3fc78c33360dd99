//! A policy server speaking openpi's websocket protocol (openpi's
//! `WebsocketPolicyServer`), so that openpi clients can drive a Rust policy.
//!
//! Each connection runs in its own thread: after the handshake the server
//! sends [`Policy::metadata`] as one binary frame, then answers each binary
//! request with one binary reply (lock-step), adding `"server_timing"`. Any
//! failure on a connection is reported as a text frame (a traceback-like
//! text whose last line is the reason), followed by close code 1011; the
//! server goes on accepting connections. Plain HTTP `GET /healthz` answers
//! `200 OK` with body `OK\n`.
//!
//! Requests on different connections reach [`Policy::infer`] concurrently;
//! inference is serialised only if the `Policy` implementation serialises
//! it (e.g. behind a `Mutex`). openpi's own server, by contrast, runs one
//! inference at a time on its event loop.

mod connection;
mod http;

use std::io;
use std::net::TcpListener;
use std::sync::Arc;
use std::time::Duration;

use rmpv::Value;

/// What the server serves: its metadata and one inference per request.
pub trait Policy: Send + Sync {
    /// The value sent as the first frame of every connection (openpi sends
    /// `{}` for most configs).
    fn metadata(&self) -> Value;

    /// The reply to one request. The request is the decoded msgpack map
    /// (arrays still as `__ndarray__` maps, see
    /// [`NdArray::from_value`](crate::msgpack_numpy::NdArray::from_value)); the reply must be a
    /// map. `Err(message)` is sent to the client as the error frame, whose
    /// last line clients show.
    fn infer(&self, observation: Value) -> Result<Value, String>;
}

/// Limits on what a connection may send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServerLimits {
    /// The largest request message, in bytes; a larger one gets the error
    /// frame and the connection is closed.
    pub max_message_bytes: usize,
}

impl Default for ServerLimits {
    /// 32 MiB, room for several 224×224 images.
    fn default() -> Self {
        ServerLimits {
            max_message_bytes: 32 << 20,
        }
    }
}

/// Binds a listener on `host:port`; port 0 picks any free port (read it
/// back with `listener.local_addr()`).
pub fn bind(host: &str, port: u16) -> io::Result<TcpListener> {
    TcpListener::bind((host, port))
}

/// Serves `policy` on `listener`, one thread per connection, until
/// accepting fails for good (the listener is unusable); transient accept
/// errors (a reset connection, too many open files) are logged and skipped.
pub fn serve(
    listener: TcpListener,
    policy: Arc<dyn Policy>,
    limits: ServerLimits,
) -> io::Result<()> {
    let mut connections: u64 = 0;
    loop {
        let (stream, peer) = match listener.accept() {
            Ok(accepted) => accepted,
            Err(e) if is_fatal_accept_error(&e) => return Err(e),
            Err(e) => {
                tracing::warn!("openpi server: accepting a connection failed: {e}");
                std::thread::sleep(Duration::from_millis(50));
                continue;
            }
        };
        connections += 1;
        let policy = Arc::clone(&policy);
        let spawned = std::thread::Builder::new()
            .name(format!("openpi-connection-{connections}"))
            .spawn(move || connection::handle(stream, peer, policy.as_ref(), limits));
        if let Err(e) = spawned {
            tracing::warn!("openpi server: no thread for the connection from {peer}: {e}");
        }
    }
}

/// Accept errors after which the listener cannot accept again.
fn is_fatal_accept_error(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::InvalidInput | io::ErrorKind::NotConnected | io::ErrorKind::Unsupported
    )
}
