//! Parsing a policy server address, `ws://HOST[:PORT][/PATH]`.

/// The port openpi's `serve_policy.py` listens on when none is given.
pub const DEFAULT_PORT: u16 = 8000;

/// A parsed `ws://HOST[:PORT][/PATH]` address.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    /// The URL as given.
    pub url: String,
    /// The host name or IP address (IPv6 without its brackets).
    pub host: String,
    /// The TCP port ([`DEFAULT_PORT`] when the URL names none).
    pub port: u16,
    /// The request path with any query, starting with `/`.
    pub path: String,
}

/// Why a URL is not a usable policy server address.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{url:?} is not a usable policy server address ({reason}); expected ws://HOST[:PORT][/PATH]"
)]
pub struct EndpointError {
    /// The URL as given.
    pub url: String,
    /// What is wrong with it.
    pub reason: String,
}

impl Endpoint {
    /// Parses `ws://HOST[:PORT][/PATH]`; `wss://` (TLS), other schemes,
    /// user info, an empty host and a port that is not 1–65535 are refused.
    pub fn parse(url: &str) -> Result<Endpoint, EndpointError> {
        let fail = |reason: &str| EndpointError {
            url: url.to_string(),
            reason: reason.to_string(),
        };
        let rest = match url.split_once("://") {
            Some((scheme, rest)) if scheme.eq_ignore_ascii_case("ws") => rest,
            Some((scheme, _)) if scheme.eq_ignore_ascii_case("wss") => {
                return Err(fail("wss:// (TLS) is not supported"))
            }
            Some((scheme, _)) => return Err(fail(&format!("the scheme {scheme}:// is not ws://"))),
            None => return Err(fail("it has no ws:// scheme")),
        };
        let split = rest.find(['/', '?']).unwrap_or(rest.len());
        let (authority, path) = rest.split_at(split);
        if authority.contains('@') {
            return Err(fail("user info before the host is not supported"));
        }
        let (host, port) = split_host_port(authority).map_err(|r| fail(&r))?;
        if host.is_empty() {
            return Err(fail("the host is empty"));
        }
        let path = if path.is_empty() {
            "/".to_string()
        } else if path.starts_with('?') {
            format!("/{path}")
        } else {
            path.to_string()
        };
        Ok(Endpoint {
            url: url.to_string(),
            host: host.to_string(),
            port,
            path,
        })
    }

    /// `HOST:PORT` for the HTTP `Host` header (IPv6 in brackets).
    pub fn authority(&self) -> String {
        if self.host.contains(':') {
            format!("[{}]:{}", self.host, self.port)
        } else {
            format!("{}:{}", self.host, self.port)
        }
    }
}

/// Splits `host[:port]` or `[v6][:port]`.
fn split_host_port(authority: &str) -> Result<(&str, u16), String> {
    let (host, port) = if let Some(v6) = authority.strip_prefix('[') {
        let (host, after) = v6.split_once(']').ok_or("the IPv6 host has no closing ]")?;
        match after {
            "" => (host, None),
            _ => match after.strip_prefix(':') {
                Some(port) => (host, Some(port)),
                None => return Err(format!("{after:?} follows the IPv6 host")),
            },
        }
    } else {
        match authority.split_once(':') {
            Some((host, port)) => (host, Some(port)),
            None => (authority, None),
        }
    };
    let port = match port {
        None => DEFAULT_PORT,
        Some(p) => match p.parse::<u16>() {
            Ok(p) if p > 0 => p,
            _ => return Err(format!("the port {p:?} is not a number from 1 to 65535")),
        },
    };
    Ok((host, port))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_host_port_and_path() {
        let e = Endpoint::parse("ws://127.0.0.1:8001/policy?x=1").unwrap();
        assert_eq!(
            (e.host.as_str(), e.port, e.path.as_str()),
            ("127.0.0.1", 8001, "/policy?x=1")
        );
        let e = Endpoint::parse("ws://robot").unwrap();
        assert_eq!(
            (e.host.as_str(), e.port, e.path.as_str()),
            ("robot", DEFAULT_PORT, "/")
        );
        let e = Endpoint::parse("ws://[::1]:9000").unwrap();
        assert_eq!(
            (e.host.as_str(), e.authority()),
            ("::1", "[::1]:9000".to_string())
        );
    }

    #[test]
    fn refuses_what_is_not_ws_host_port() {
        for (url, reason) in [
            ("http://x", "the scheme http:// is not ws://"),
            ("wss://x:443", "wss:// (TLS) is not supported"),
            ("ws://", "the host is empty"),
            ("ws://:8000", "the host is empty"),
            (
                "ws://host:notaport",
                "the port \"notaport\" is not a number from 1 to 65535",
            ),
            (
                "ws://host:0",
                "the port \"0\" is not a number from 1 to 65535",
            ),
            ("localhost:8000", "it has no ws:// scheme"),
            (
                "ws://u@host:1",
                "user info before the host is not supported",
            ),
        ] {
            let err = Endpoint::parse(url).unwrap_err();
            assert_eq!(err.reason, reason, "{url}");
            assert_eq!(
                err.to_string(),
                format!("{url:?} is not a usable policy server address ({reason}); expected ws://HOST[:PORT][/PATH]")
            );
        }
    }
}
