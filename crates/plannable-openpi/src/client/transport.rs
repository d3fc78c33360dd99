//! Opening the TCP connection to a policy server, with timeouts.

use std::io;
use std::net::{TcpStream, ToSocketAddrs};
use std::time::Duration;

use super::ClientError;
use crate::endpoint::Endpoint;

/// Connects to `endpoint` within `timeout` per address tried, and sets the
/// read and write timeouts of the socket to `timeout`.
pub(super) fn open(endpoint: &Endpoint, timeout: Duration) -> Result<TcpStream, ClientError> {
    let url = || endpoint.url.clone();
    let addrs: Vec<_> = (endpoint.host.as_str(), endpoint.port)
        .to_socket_addrs()
        .map_err(|source| ClientError::Resolve { url: url(), source })?
        .collect();
    let mut last = None;
    for addr in &addrs {
        match TcpStream::connect_timeout(addr, timeout) {
            Ok(stream) => {
                let set = |r: io::Result<()>| {
                    r.map_err(|source| ClientError::Connect { url: url(), source })
                };
                set(stream.set_read_timeout(Some(timeout)))?;
                set(stream.set_write_timeout(Some(timeout)))?;
                set(stream.set_nodelay(true))?;
                return Ok(stream);
            }
            Err(e) => last = Some(e),
        }
    }
    Err(match last {
        Some(e) if e.kind() == io::ErrorKind::ConnectionRefused => {
            ClientError::NotListening { url: url() }
        }
        Some(e) if is_timeout(&e) => timeout_error(endpoint, timeout),
        Some(source) => ClientError::Connect { url: url(), source },
        None => ClientError::Resolve {
            url: url(),
            source: io::Error::new(io::ErrorKind::NotFound, "no address found"),
        },
    })
}

/// Whether an I/O error is an expired socket timeout (`WouldBlock` on Unix,
/// `TimedOut` on Windows and for `connect_timeout`).
pub(super) fn is_timeout(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
    )
}

/// The [`ClientError::Timeout`] for `endpoint`.
pub(super) fn timeout_error(endpoint: &Endpoint, timeout: Duration) -> ClientError {
    ClientError::Timeout {
        url: endpoint.url.clone(),
        seconds: timeout.as_secs_f64(),
    }
}
