//! One client connection of the policy server: handshake, metadata frame,
//! then lock-step requests and replies until the client leaves or fails.

use std::io::Read;
use std::net::{Shutdown, SocketAddr, TcpStream};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::{Duration, Instant};

use rmpv::Value;
use tungstenite::error::{CapacityError, ProtocolError};
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::protocol::{CloseFrame, WebSocketConfig};
use tungstenite::{Message, WebSocket};

use super::http::{answer_health_check, is_health_check, read_head, Replayed};
use super::{Policy, ServerLimits};
use crate::msgpack_numpy::{pack, unpack};

/// How long a new connection may take to send its HTTP request head.
const HEAD_TIMEOUT: Duration = Duration::from_secs(10);
/// After an error, how long to wait for the client's remaining bytes.
const DRAIN_IDLE: Duration = Duration::from_secs(2);
/// After an error, the longest time spent draining the client's bytes.
const DRAIN_TOTAL: Duration = Duration::from_secs(10);
/// openpi's close reason after an error frame.
const CLOSE_REASON: &str = "Internal server error. Traceback included in previous frame.";

/// Serves one connection to its end; errors are logged, never propagated.
pub(super) fn handle(
    mut stream: TcpStream,
    peer: SocketAddr,
    policy: &dyn Policy,
    limits: ServerLimits,
) {
    let _ = stream.set_nodelay(true);
    let head = match stream
        .set_read_timeout(Some(HEAD_TIMEOUT))
        .and_then(|()| read_head(&mut stream))
    {
        Ok(head) => head,
        Err(e) => {
            tracing::info!("openpi server: {peer} sent no request head: {e}");
            return;
        }
    };
    if is_health_check(&head) {
        if let Err(e) = answer_health_check(&mut stream) {
            tracing::info!("openpi server: answering {peer}'s health check failed: {e}");
        }
        return;
    }
    if let Err(e) = stream.set_read_timeout(None) {
        tracing::warn!("openpi server: {peer}: {e}");
        return;
    }
    let config = WebSocketConfig::default()
        .max_message_size(Some(limits.max_message_bytes))
        .max_frame_size(Some(limits.max_message_bytes));
    let mut socket =
        match tungstenite::accept_with_config(Replayed::new(head, stream), Some(config)) {
            Ok(socket) => socket,
            Err(e) => {
                tracing::info!("openpi server: the websocket handshake with {peer} failed: {e}");
                return;
            }
        };
    tracing::info!("openpi server: connection from {peer} opened");
    match serve_requests(&mut socket, policy) {
        Ok(()) => tracing::info!("openpi server: connection from {peer} closed"),
        Err(Failure { request, reason }) => {
            tracing::warn!("openpi server: request {request} from {peer} failed: {reason}");
            let text = format!(
                "Error in the plannable-openpi policy server while serving request {request} from {peer}:\n{reason}\n"
            );
            send_error(&mut socket, &text);
        }
    }
}

/// Why a connection ends with an error frame.
struct Failure {
    /// 1 for the first request of the connection.
    request: u64,
    /// One sentence, the error text's last line.
    reason: String,
}

/// The metadata frame, then requests until the client closes (`Ok`) or
/// something fails (`Err`). A broken connection also ends with `Ok`: there
/// is no one left to tell.
fn serve_requests(socket: &mut WebSocket<Replayed>, policy: &dyn Policy) -> Result<(), Failure> {
    let mut request = 0u64;
    let fail = |request, reason| Err(Failure { request, reason });
    if send_binary(socket, pack(&policy.metadata())).is_err() {
        return Ok(());
    }
    let mut prev_total_ms: Option<f64> = None;
    loop {
        let start = Instant::now();
        let bytes = match read_request(socket) {
            Ok(Some(Incoming::Binary(bytes))) => bytes,
            Ok(Some(Incoming::Text)) => {
                return fail(
                    request + 1,
                    "the request is a text frame where a binary msgpack frame was expected".into(),
                )
            }
            Ok(None) => return Ok(()),
            Err(reason) => return fail(request + 1, reason),
        };
        request += 1;
        let observation = match unpack(&bytes) {
            Ok(value @ Value::Map(_)) => value,
            Ok(other) => {
                return fail(
                    request,
                    format!(
                        "the request is a msgpack {} where a map was expected",
                        kind(&other)
                    ),
                )
            }
            Err(e) => return fail(request, format!("the request is not msgpack-numpy: {e}")),
        };
        let infer_start = Instant::now();
        let reply = catch_unwind(AssertUnwindSafe(|| policy.infer(observation)));
        let infer_ms = infer_start.elapsed().as_secs_f64() * 1000.0;
        let mut entries = match reply {
            Ok(Ok(Value::Map(entries))) => entries,
            Ok(Ok(other)) => {
                return fail(
                    request,
                    format!(
                        "the policy returned a msgpack {} where a map was expected",
                        kind(&other)
                    ),
                )
            }
            Ok(Err(message)) => return fail(request, message),
            Err(panic) => {
                return fail(
                    request,
                    format!("the policy panicked: {}", panic_message(panic.as_ref())),
                )
            }
        };
        let mut timing = vec![(Value::from("infer_ms"), Value::F64(infer_ms))];
        if let Some(ms) = prev_total_ms {
            timing.push((Value::from("prev_total_ms"), Value::F64(ms)));
        }
        set_entry(&mut entries, "server_timing", Value::Map(timing));
        if send_binary(socket, pack(&Value::Map(entries))).is_err() {
            return Ok(());
        }
        // Like openpi: from the start of waiting for this request to the reply sent.
        prev_total_ms = Some(start.elapsed().as_secs_f64() * 1000.0);
    }
}

/// A data message from the client.
enum Incoming {
    Binary(tungstenite::Bytes),
    Text,
}

/// The next data message; `Ok(None)` when the client closed or the
/// connection broke, `Err(reason)` for a message the server refuses.
fn read_request(socket: &mut WebSocket<Replayed>) -> Result<Option<Incoming>, String> {
    loop {
        match socket.read() {
            Ok(Message::Binary(bytes)) => return Ok(Some(Incoming::Binary(bytes))),
            Ok(Message::Text(_)) => return Ok(Some(Incoming::Text)),
            Ok(Message::Ping(_) | Message::Pong(_) | Message::Frame(_) | Message::Close(_)) => continue,
            Err(tungstenite::Error::Capacity(CapacityError::MessageTooLong { size, max_size })) => {
                return Err(format!(
                    "the request of {size} bytes is larger than the server's limit of {max_size} bytes"
                ))
            }
            Err(tungstenite::Error::Protocol(ProtocolError::ResetWithoutClosingHandshake))
            | Err(tungstenite::Error::ConnectionClosed)
            | Err(tungstenite::Error::AlreadyClosed)
            | Err(tungstenite::Error::Io(_)) => return Ok(None),
            Err(e) => return Err(format!("the request broke the websocket protocol: {e}")),
        }
    }
}

/// Sends one binary frame.
fn send_binary(socket: &mut WebSocket<Replayed>, bytes: Vec<u8>) -> Result<(), tungstenite::Error> {
    socket.send(Message::Binary(bytes.into()))
}

/// openpi's error path: the text frame, close 1011, then the end of the
/// TCP stream. The client's remaining bytes are read and dropped (until it
/// closes, or [`DRAIN_IDLE`] without any) so that a client still sending an
/// oversized request can finish and read the error instead of a reset.
fn send_error(socket: &mut WebSocket<Replayed>, text: &str) {
    let _ = socket.send(Message::Text(text.into()));
    let _ = socket.close(Some(CloseFrame {
        code: CloseCode::Error,
        reason: CLOSE_REASON.into(),
    }));
    let _ = socket.flush();
    let stream = &mut socket.get_mut().inner;
    let _ = stream.shutdown(Shutdown::Write);
    let _ = stream.set_read_timeout(Some(DRAIN_IDLE));
    let start = Instant::now();
    let mut buf = [0u8; 64 * 1024];
    while start.elapsed() < DRAIN_TOTAL {
        match stream.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(_) => continue,
        }
    }
}

/// Sets `key` in a map's entries, replacing an existing entry like a Python
/// dict assignment.
fn set_entry(entries: &mut Vec<(Value, Value)>, key: &str, value: Value) {
    match entries.iter_mut().find(|(k, _)| k.as_str() == Some(key)) {
        Some(entry) => entry.1 = value,
        None => entries.push((Value::from(key), value)),
    }
}

/// The msgpack type of a value, for error messages.
fn kind(value: &Value) -> &'static str {
    match value {
        Value::Nil => "nil",
        Value::Boolean(_) => "bool",
        Value::Integer(_) => "integer",
        Value::F32(_) | Value::F64(_) => "float",
        Value::String(_) => "string",
        Value::Binary(_) => "binary",
        Value::Array(_) => "array",
        Value::Map(_) => "map",
        Value::Ext(..) => "ext",
    }
}

/// The message of a caught panic.
fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = panic.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = panic.downcast_ref::<String>() {
        s.clone()
    } else {
        "a non-string panic payload".to_string()
    }
}
