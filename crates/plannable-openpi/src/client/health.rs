//! openpi's plain-HTTP health check, `GET /healthz`.

use std::io::{Read, Write};
use std::time::Duration;

use super::transport::{is_timeout, open, timeout_error};
use super::ClientError;
use crate::endpoint::Endpoint;

/// Asks the server at `url` (`ws://HOST[:PORT]`; the path is ignored) for
/// `GET /healthz` over plain HTTP: `Ok(true)` when it answers `200`,
/// `Ok(false)` for any other status, an error when nothing answers.
pub fn health_check(url: &str, timeout: Duration) -> Result<bool, ClientError> {
    let endpoint = Endpoint::parse(url)?;
    let mut stream = open(&endpoint, timeout)?;
    let io_error = |source: std::io::Error| {
        if is_timeout(&source) {
            timeout_error(&endpoint, timeout)
        } else {
            ClientError::Io {
                url: endpoint.url.clone(),
                source,
            }
        }
    };
    let request = format!(
        "GET /healthz HTTP/1.1\r\nHost: {}\r\nConnection: close\r\n\r\n",
        endpoint.authority()
    );
    stream.write_all(request.as_bytes()).map_err(io_error)?;
    let mut head = Vec::new();
    let mut buf = [0u8; 512];
    while !head.windows(2).any(|w| w == b"\r\n") && head.len() < 8192 {
        let n = stream.read(&mut buf).map_err(io_error)?;
        if n == 0 {
            break;
        }
        head.extend_from_slice(&buf[..n]);
    }
    let line = String::from_utf8_lossy(&head);
    let line = line.lines().next().unwrap_or("");
    let mut parts = line.split_whitespace();
    match (parts.next(), parts.next()) {
        (Some(version), Some(status)) if version.starts_with("HTTP/") => Ok(status == "200"),
        _ => Err(ClientError::Protocol {
            url: endpoint.url.clone(),
            reason: format!(
                "its answer to GET /healthz begins {line:?} where an HTTP status line was expected"
            ),
        }),
    }
}
