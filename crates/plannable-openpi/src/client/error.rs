//! What can go wrong talking to a policy server, one sentence each.

use std::io;

use crate::endpoint::EndpointError;

/// A failure of [`Client`](super::Client) or [`health_check`](super::health_check);
/// each displays as one sentence naming the server's URL.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The URL is not `ws://HOST[:PORT][/PATH]`.
    #[error(transparent)]
    InvalidUrl(#[from] EndpointError),
    /// The host name did not resolve to an address.
    #[error("the host of {url} could not be resolved")]
    Resolve {
        /// The server's URL.
        url: String,
        /// The resolver's error.
        source: io::Error,
    },
    /// Nothing accepts TCP connections on that port.
    #[error("no policy server is listening at {url} (connection refused)")]
    NotListening {
        /// The server's URL.
        url: String,
    },
    /// The TCP connection failed for another reason than a refusal or a timeout.
    #[error("could not connect to the policy server at {url}")]
    Connect {
        /// The server's URL.
        url: String,
        /// The socket error.
        source: io::Error,
    },
    /// The server did not answer within the client's timeout; the socket has
    /// been closed so that a late reply is never taken for the next one.
    #[error("the policy server at {url} did not answer within {seconds} s")]
    Timeout {
        /// The server's URL.
        url: String,
        /// The timeout that expired.
        seconds: f64,
    },
    /// The HTTP upgrade to a websocket failed.
    #[error("the websocket handshake with {url} failed ({reason})")]
    Handshake {
        /// The server's URL.
        url: String,
        /// What went wrong.
        reason: String,
    },
    /// The server sent a text frame, openpi's way of reporting an exception:
    /// the traceback; the server closes the connection after it.
    #[error("the policy server at {url} failed: {last_line}")]
    Server {
        /// The server's URL.
        url: String,
        /// The traceback's last non-empty line (the exception and its message).
        last_line: String,
        /// The whole text the server sent.
        traceback: String,
    },
    /// The server closed the connection (a close frame or end of stream).
    #[error("the policy server at {url} closed the connection ({detail})")]
    Closed {
        /// The server's URL.
        url: String,
        /// The close code and reason, or how the stream ended.
        detail: String,
    },
    /// The connection broke (reset, broken pipe, ...).
    #[error("the connection to the policy server at {url} broke")]
    Io {
        /// The server's URL.
        url: String,
        /// The socket error.
        source: io::Error,
    },
    /// The server sent something the openpi protocol does not allow.
    #[error("the policy server at {url} broke the openpi protocol: {reason}")]
    Protocol {
        /// The server's URL.
        url: String,
        /// What was received where what was expected.
        reason: String,
    },
    /// An earlier error closed this client's connection.
    #[error("the connection to the policy server at {url} was closed by an earlier error; reconnect before calling infer again")]
    Disconnected {
        /// The server's URL.
        url: String,
    },
}

impl ClientError {
    /// Whether the connection went away under a request that may well
    /// succeed on a fresh connection (the server closed it, e.g. openpi's
    /// keepalive timeout after a long pause, or it broke, or an earlier error
    /// closed it): a caller may [`reconnect`](super::Client::reconnect) once
    /// and retry. Server errors, timeouts and protocol violations are not
    /// "lost": the same request would likely fail the same way.
    pub fn is_connection_lost(&self) -> bool {
        matches!(
            self,
            ClientError::Closed { .. } | ClientError::Io { .. } | ClientError::Disconnected { .. }
        )
    }
}
