//! A blocking client for an openpi policy server (openpi's
//! `WebsocketClientPolicy`): connect, read the metadata frame, then
//! lock-step `infer` calls, one binary frame out and one back.
//!
//! The client answers the server's keepalive pings only while it is inside
//! [`Client::infer`] (tungstenite replies from within `read`). An openpi
//! server drops a client that leaves about 20–40 s between calls; the next
//! call then fails with an error whose
//! [`is_connection_lost`](ClientError::is_connection_lost) is true, and
//! [`Client::reconnect`] opens a fresh connection.

mod error;
mod health;
mod transport;

pub use error::ClientError;
pub use health::health_check;

use std::net::TcpStream;
use std::time::Duration;

use rmpv::Value;
use tungstenite::protocol::WebSocketConfig;
use tungstenite::{HandshakeError, Message, WebSocket};

use crate::endpoint::Endpoint;
use crate::msgpack_numpy::unpack;
use transport::{is_timeout, open, timeout_error};

/// One connection to an openpi policy server.
#[derive(Debug)]
pub struct Client {
    endpoint: Endpoint,
    timeout: Duration,
    socket: Option<WebSocket<TcpStream>>,
    metadata: Value,
}

impl Client {
    /// Connects to `url` (`ws://HOST[:PORT][/PATH]`, port 8000 when none is
    /// given, like openpi), performs the websocket handshake (no
    /// compression) and reads the server's metadata frame. `timeout` bounds
    /// the TCP connect and every socket read and write, here and in
    /// [`infer`](Self::infer).
    pub fn connect(url: &str, timeout: Duration) -> Result<Client, ClientError> {
        let endpoint = Endpoint::parse(url)?;
        let (socket, metadata) = open_session(&endpoint, timeout)?;
        Ok(Client {
            endpoint,
            timeout,
            socket: Some(socket),
            metadata,
        })
    }

    /// Drops the current connection, if any, and opens a new one to the same
    /// URL; the metadata is read again.
    pub fn reconnect(&mut self) -> Result<(), ClientError> {
        self.close();
        let (socket, metadata) = open_session(&self.endpoint, self.timeout)?;
        self.socket = Some(socket);
        self.metadata = metadata;
        Ok(())
    }

    /// The URL this client was given.
    pub fn url(&self) -> &str {
        &self.endpoint.url
    }

    /// The metadata the server sent after the handshake (`{}` for most
    /// openpi configs).
    pub fn metadata(&self) -> &Value {
        &self.metadata
    }

    /// Sends one observation (usually a map of msgpack-numpy values) and
    /// returns the server's reply. Any error closes the connection: a later
    /// call fails with [`ClientError::Disconnected`] until
    /// [`reconnect`](Self::reconnect).
    pub fn infer(&mut self, observation: &Value) -> Result<Value, ClientError> {
        let Some(socket) = self.socket.as_mut() else {
            return Err(ClientError::Disconnected {
                url: self.endpoint.url.clone(),
            });
        };
        let result = exchange(socket, &self.endpoint, self.timeout, observation);
        if result.is_err() {
            // Dropping the socket closes it, so a late reply can never be
            // read as the answer to a later request.
            self.socket = None;
        }
        result
    }

    /// Sends a close frame (best effort, bounded by the write timeout) and
    /// drops the connection.
    fn close(&mut self) {
        if let Some(mut socket) = self.socket.take() {
            let _ = socket.close(None);
            let _ = socket.flush();
        }
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        self.close();
    }
}

/// TCP connect, websocket handshake and the metadata frame.
fn open_session(
    endpoint: &Endpoint,
    timeout: Duration,
) -> Result<(WebSocket<TcpStream>, Value), ClientError> {
    let stream = open(endpoint, timeout)?;
    let request = format!("ws://{}{}", endpoint.authority(), endpoint.path);
    // openpi's client uses max_size=None: no limit on what the server sends.
    let config = WebSocketConfig::default()
        .max_message_size(None)
        .max_frame_size(None);
    let handshake = |reason: String| ClientError::Handshake {
        url: endpoint.url.clone(),
        reason,
    };
    let mut socket = match tungstenite::client::client_with_config(request, stream, Some(config)) {
        Ok((socket, _response)) => socket,
        Err(HandshakeError::Interrupted(_)) => return Err(timeout_error(endpoint, timeout)),
        Err(HandshakeError::Failure(tungstenite::Error::Http(response))) => {
            return Err(handshake(format!(
                "the server answered HTTP {} instead of switching to a websocket",
                response.status()
            )))
        }
        Err(HandshakeError::Failure(tungstenite::Error::Io(e))) if is_timeout(&e) => {
            return Err(timeout_error(endpoint, timeout))
        }
        Err(HandshakeError::Failure(e)) => return Err(handshake(e.to_string())),
    };
    let metadata = read_reply(&mut socket, endpoint, timeout, "the metadata frame")?;
    Ok((socket, metadata))
}

/// One request and its reply.
fn exchange(
    socket: &mut WebSocket<TcpStream>,
    endpoint: &Endpoint,
    timeout: Duration,
    observation: &Value,
) -> Result<Value, ClientError> {
    let bytes = crate::msgpack_numpy::pack(observation);
    socket
        .send(Message::Binary(bytes.into()))
        .map_err(|e| socket_error(e, endpoint, timeout))?;
    read_reply(socket, endpoint, timeout, "the reply")
}

/// Reads until one binary frame arrives (pings are answered inside `read`)
/// and decodes it; a text frame is the server's traceback.
fn read_reply(
    socket: &mut WebSocket<TcpStream>,
    endpoint: &Endpoint,
    timeout: Duration,
    what: &str,
) -> Result<Value, ClientError> {
    let url = || endpoint.url.clone();
    loop {
        let message = socket
            .read()
            .map_err(|e| socket_error(e, endpoint, timeout))?;
        match message {
            Message::Binary(bytes) => {
                return unpack(&bytes).map_err(|e| ClientError::Protocol {
                    url: url(),
                    reason: format!("{what} is not msgpack-numpy: {e}"),
                })
            }
            Message::Text(text) => {
                let traceback = text.as_str().to_string();
                let last_line = traceback
                    .lines()
                    .rev()
                    .map(str::trim)
                    .find(|l| !l.is_empty())
                    .unwrap_or("(the server sent an empty error text)")
                    .to_string();
                return Err(ClientError::Server {
                    url: url(),
                    last_line,
                    traceback,
                });
            }
            Message::Close(frame) => {
                let detail = match frame {
                    Some(f) if f.reason.is_empty() => format!("close code {}", u16::from(f.code)),
                    Some(f) => format!("close code {}: {}", u16::from(f.code), f.reason.as_str()),
                    None => "a close frame without a code".to_string(),
                };
                return Err(ClientError::Closed { url: url(), detail });
            }
            Message::Ping(_) | Message::Pong(_) | Message::Frame(_) => continue,
        }
    }
}

/// Maps a tungstenite error on an open connection.
fn socket_error(e: tungstenite::Error, endpoint: &Endpoint, timeout: Duration) -> ClientError {
    use tungstenite::error::ProtocolError;
    let url = endpoint.url.clone();
    match e {
        tungstenite::Error::Io(e) if is_timeout(&e) => timeout_error(endpoint, timeout),
        tungstenite::Error::Io(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
            ClientError::Closed {
                url,
                detail: "the stream ended".to_string(),
            }
        }
        tungstenite::Error::Io(source) => ClientError::Io { url, source },
        tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed => {
            ClientError::Closed {
                url,
                detail: "the websocket was already closed".to_string(),
            }
        }
        tungstenite::Error::Protocol(ProtocolError::ResetWithoutClosingHandshake) => {
            ClientError::Closed {
                url,
                detail: "the stream ended without a close frame".to_string(),
            }
        }
        other => ClientError::Protocol {
            url,
            reason: other.to_string(),
        },
    }
}
