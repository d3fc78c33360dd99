//! The HTTP side of a connection before any websocket: reading the request
//! head, answering openpi's `GET /healthz`, and handing the bytes already
//! read on to the websocket handshake.

use std::io::{self, Read, Write};
use std::net::TcpStream;

/// The most bytes of request head read before giving up on finding its end.
const MAX_HEAD_BYTES: usize = 16 * 1024;

/// Reads from `stream` until the end of the HTTP request head (`\r\n\r\n`),
/// the end of the stream, or [`MAX_HEAD_BYTES`]; returns every byte read.
pub(super) fn read_head(stream: &mut TcpStream) -> io::Result<Vec<u8>> {
    let mut head = Vec::new();
    let mut buf = [0u8; 2048];
    while !head.windows(4).any(|w| w == b"\r\n\r\n") && head.len() < MAX_HEAD_BYTES {
        let n = stream.read(&mut buf)?;
        if n == 0 {
            break;
        }
        head.extend_from_slice(&buf[..n]);
    }
    Ok(head)
}

/// Whether the request line asks for `/healthz` (openpi answers it whatever
/// the method and headers, before any upgrade).
pub(super) fn is_health_check(head: &[u8]) -> bool {
    let line_end = head
        .windows(2)
        .position(|w| w == b"\r\n")
        .unwrap_or(head.len());
    let mut parts = head[..line_end].split(|&b| b == b' ');
    let _method = parts.next();
    parts.next() == Some(b"/healthz")
}

/// Answers the health check: `200 OK` with body `OK\n`, then closes.
pub(super) fn answer_health_check(stream: &mut TcpStream) -> io::Result<()> {
    stream.write_all(
        b"HTTP/1.1 200 OK\r\nContent-Type: text/plain; charset=utf-8\r\n\
          Content-Length: 3\r\nConnection: close\r\n\r\nOK\n",
    )?;
    stream.flush()?;
    stream.shutdown(std::net::Shutdown::Write)
}

/// A TCP stream whose first reads return bytes already taken off it, so
/// the websocket handshake sees the request head that [`read_head`] read.
#[derive(Debug)]
pub(super) struct Replayed {
    prefix: Vec<u8>,
    pos: usize,
    /// The connection itself.
    pub(super) inner: TcpStream,
}

impl Replayed {
    /// Replays `prefix` before reading on from `inner`.
    pub(super) fn new(prefix: Vec<u8>, inner: TcpStream) -> Replayed {
        Replayed {
            prefix,
            pos: 0,
            inner,
        }
    }
}

impl Read for Replayed {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.pos < self.prefix.len() {
            let n = buf.len().min(self.prefix.len() - self.pos);
            buf[..n].copy_from_slice(&self.prefix[self.pos..self.pos + n]);
            self.pos += n;
            return Ok(n);
        }
        self.inner.read(buf)
    }
}

impl Write for Replayed {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.inner.write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recognises_the_health_check_path_only() {
        assert!(is_health_check(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n"));
        assert!(!is_health_check(b"GET / HTTP/1.1\r\n\r\n"));
        assert!(!is_health_check(b"GET /healthz/x HTTP/1.1\r\n\r\n"));
        assert!(!is_health_check(b""));
    }
}
