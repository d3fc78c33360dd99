//! The Rust client against the Rust server, in-process on loopback.

mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use common::*;
use plannable_openpi::{
    health_check, map_get, Client, ClientError, NdArray, NpScalar, ServerLimits,
};
use rmpv::Value;

const TIMEOUT: Duration = Duration::from_secs(10);

#[test]
fn round_trip_returns_the_policys_actions_and_server_timing() {
    let url = start_server(TestPolicy::default(), ServerLimits::default());
    let mut client = Client::connect(&url, TIMEOUT).unwrap();
    assert_eq!(client.metadata(), &test_metadata());
    assert_eq!(client.url(), url);
    let states: [&[f32]; 3] = [&[0.5, -1.0], &[0.0, 2.0, 0.25], &[-3.0]];
    for (i, state) in states.iter().enumerate() {
        let reply = client
            .infer(&observation(state, &format!("step {i}")))
            .unwrap();
        let (array, values) = actions_of(&reply);
        assert_eq!(array.dtype, "<f4");
        assert_eq!(array.shape, vec![3, state.len()]);
        assert_eq!(values, expected_actions(state));
        assert_eq!(
            map_get(&reply, "prompt").unwrap().as_str(),
            Some(format!("step {i}").as_str())
        );
        let flag = NpScalar::from_value(map_get(&reply, "flag").unwrap())
            .unwrap()
            .unwrap();
        assert_eq!(
            (flag.dtype.as_str(), &flag.value),
            ("|b1", &Value::Boolean(true))
        );
        let timing = map_get(&reply, "server_timing").unwrap();
        assert!(matches!(map_get(timing, "infer_ms"), Some(Value::F64(ms)) if *ms >= 0.0));
        let prev = map_get(timing, "prev_total_ms");
        if i == 0 {
            assert!(prev.is_none(), "prev_total_ms on the first reply");
        } else {
            assert!(matches!(prev, Some(Value::F64(ms)) if *ms >= 0.0));
        }
    }
}

#[test]
fn large_images_travel_as_bin32() {
    let url = start_server(TestPolicy::default(), ServerLimits::default());
    let mut client = Client::connect(&url, TIMEOUT).unwrap();
    let pixels: Vec<u8> = (0..224 * 224 * 3).map(|i| (i % 251) as u8).collect();
    let sum: u64 = pixels.iter().map(|&b| b as u64).sum();
    let mut obs = observation(&[1.0], "image");
    if let Value::Map(entries) = &mut obs {
        let image = NdArray::from_u8(vec![224, 224, 3], pixels).unwrap();
        entries.push((Value::from("observation/image"), image.to_value()));
    }
    assert!(plannable_openpi::pack(&obs)
        .windows(5)
        .any(|w| w == [0xc6, 0x00, 0x02, 0x4c, 0x00]));
    let reply = client.infer(&obs).unwrap();
    assert_eq!(map_get(&reply, "image_sum").unwrap().as_u64(), Some(sum));
}

#[test]
fn a_policy_error_reaches_the_client_and_the_server_keeps_serving() {
    let url = start_server(TestPolicy::default(), ServerLimits::default());
    let mut client = Client::connect(&url, TIMEOUT).unwrap();
    let err = client
        .infer(&map(vec![("fail", Value::Boolean(true))]))
        .unwrap_err();
    match &err {
        ClientError::Server {
            url: u,
            last_line,
            traceback,
        } => {
            assert_eq!(u, &url);
            assert_eq!(last_line, FAIL_MESSAGE);
            assert!(
                traceback.contains("request 1 from 127.0.0.1:"),
                "{traceback}"
            );
        }
        other => panic!("expected a server error, got {other:?}"),
    }
    assert_eq!(
        err.to_string(),
        format!("the policy server at {url} failed: {FAIL_MESSAGE}")
    );
    assert!(!err.is_connection_lost());
    let again = client.infer(&observation(&[1.0], "x")).unwrap_err();
    assert!(
        matches!(again, ClientError::Disconnected { .. }),
        "{again:?}"
    );
    assert!(again.is_connection_lost());
    client.reconnect().unwrap();
    let (_, values) = actions_of(&client.infer(&observation(&[1.0], "x")).unwrap());
    assert_eq!(values, expected_actions(&[1.0]));
    let mut other = Client::connect(&url, TIMEOUT).unwrap();
    assert!(other.infer(&observation(&[2.0], "y")).is_ok());
}

#[test]
fn a_non_map_request_gets_the_error_frame() {
    let url = start_server(TestPolicy::default(), ServerLimits::default());
    let mut client = Client::connect(&url, TIMEOUT).unwrap();
    let err = client
        .infer(&Value::Array(vec![Value::from(1)]))
        .unwrap_err();
    assert!(
        matches!(&err, ClientError::Server { last_line, .. } if last_line == "the request is a msgpack array where a map was expected"),
        "{err:?}"
    );
}

#[test]
fn a_panicking_policy_gets_the_error_frame() {
    let url = start_server(TestPolicy::default(), ServerLimits::default());
    let mut client = Client::connect(&url, TIMEOUT).unwrap();
    let err = client
        .infer(&map(vec![("panic", Value::Boolean(true))]))
        .unwrap_err();
    assert!(
        matches!(&err, ClientError::Server { last_line, .. } if last_line == "the policy panicked: the test policy was asked to panic"),
        "{err:?}"
    );
    assert!(Client::connect(&url, TIMEOUT)
        .unwrap()
        .infer(&observation(&[1.0], "x"))
        .is_ok());
}

#[test]
fn an_oversized_request_gets_the_error_frame() {
    let limit = 64 * 1024;
    let url = start_server(
        TestPolicy::default(),
        ServerLimits {
            max_message_bytes: limit,
        },
    );
    // Small enough to sit in the socket buffers, and far larger than them
    // (the server must drain what the client is still sending).
    for size in [100_000usize, 16 << 20] {
        let mut client = Client::connect(&url, TIMEOUT).unwrap();
        let mut obs = observation(&[1.0], "big");
        if let Value::Map(entries) = &mut obs {
            let blob = NdArray::from_u8(vec![size], vec![7; size]).unwrap();
            entries.push((Value::from("observation/image"), blob.to_value()));
        }
        let sent = plannable_openpi::pack(&obs).len();
        let err = client.infer(&obs).unwrap_err();
        let want = format!(
            "the request of {sent} bytes is larger than the server's limit of {limit} bytes"
        );
        assert!(
            matches!(&err, ClientError::Server { last_line, .. } if *last_line == want),
            "{err:?}"
        );
    }
    let mut client = Client::connect(&url, TIMEOUT).unwrap();
    assert!(client.infer(&observation(&[1.0], "small")).is_ok());
}

#[test]
fn health_check_answers_true() {
    let url = start_server(TestPolicy::default(), ServerLimits::default());
    assert!(health_check(&url, TIMEOUT).unwrap());
    // the health check does not disturb websocket clients
    assert!(Client::connect(&url, TIMEOUT)
        .unwrap()
        .infer(&observation(&[1.0], "x"))
        .is_ok());
}

#[test]
fn a_closed_port_is_reported_as_no_server_listening() {
    let url = format!("ws://127.0.0.1:{}", free_port());
    let err = Client::connect(&url, TIMEOUT).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!("no policy server is listening at {url} (connection refused)")
    );
    let err = health_check(&url, TIMEOUT).unwrap_err();
    assert!(matches!(err, ClientError::NotListening { .. }), "{err:?}");
}

#[test]
fn a_server_that_never_replies_times_out_and_the_socket_is_closed() {
    let policy = TestPolicy {
        slow_delay: Duration::from_secs(3),
        ..TestPolicy::default()
    };
    let url = start_server(policy, ServerLimits::default());
    let mut client = Client::connect(&url, Duration::from_millis(300)).unwrap();
    let mut slow = observation(&[1.0], "slow");
    if let Value::Map(entries) = &mut slow {
        entries.push((Value::from("slow"), Value::Boolean(true)));
    }
    let err = client.infer(&slow).unwrap_err();
    assert!(
        matches!(err, ClientError::Timeout { seconds, .. } if seconds == 0.3),
        "{err:?}"
    );
    assert_eq!(
        err.to_string(),
        format!("the policy server at {url} did not answer within 0.3 s")
    );
    // The late reply is never read: the connection is gone.
    let err = client.infer(&observation(&[1.0], "x")).unwrap_err();
    assert!(matches!(err, ClientError::Disconnected { .. }), "{err:?}");
}

#[test]
fn connections_are_served_concurrently() {
    let policy = TestPolicy {
        slow_delay: Duration::from_secs(2),
        ..TestPolicy::default()
    };
    let url = start_server(policy, ServerLimits::default());
    let slow_done = Arc::new(AtomicBool::new(false));
    let slow = {
        let (url, done) = (url.clone(), Arc::clone(&slow_done));
        std::thread::spawn(move || {
            let mut client = Client::connect(&url, TIMEOUT).unwrap();
            let mut obs = observation(&[1.0], "slow");
            if let Value::Map(entries) = &mut obs {
                entries.push((Value::from("slow"), Value::Boolean(true)));
            }
            client.infer(&obs).unwrap();
            done.store(true, Ordering::SeqCst);
        })
    };
    std::thread::sleep(Duration::from_millis(200));
    let mut fast = Client::connect(&url, TIMEOUT).unwrap();
    fast.infer(&observation(&[1.0], "fast")).unwrap();
    assert!(
        !slow_done.load(Ordering::SeqCst),
        "the fast request waited for the slow one"
    );
    slow.join().unwrap();
}

#[test]
fn invalid_urls_are_refused_with_what_was_expected() {
    for url in ["http://x", "ws://", "ws://host:notaport", "wss://host:443"] {
        let err = Client::connect(url, TIMEOUT).unwrap_err();
        assert!(matches!(err, ClientError::InvalidUrl(_)), "{url}: {err:?}");
        assert!(
            err.to_string()
                .ends_with("expected ws://HOST[:PORT][/PATH]"),
            "{err}"
        );
        assert!(matches!(
            health_check(url, TIMEOUT),
            Err(ClientError::InvalidUrl(_))
        ));
    }
}

#[test]
fn on_the_wire_metadata_comes_first_and_errors_close_with_1011() {
    use tungstenite::protocol::frame::coding::CloseCode;
    use tungstenite::Message;
    let url = start_server(TestPolicy::default(), ServerLimits::default());
    let (mut socket, _) = tungstenite::connect(url.as_str()).unwrap();
    match socket.read().unwrap() {
        Message::Binary(bytes) => {
            assert_eq!(bytes.as_ref(), plannable_openpi::pack(&test_metadata()))
        }
        other => panic!("expected the metadata frame, got {other:?}"),
    }
    // an array of two with only one element: truncated msgpack
    socket
        .send(Message::Binary(vec![0x92, 0x01].into()))
        .unwrap();
    match socket.read().unwrap() {
        Message::Text(text) => {
            let last = text.as_str().lines().last().unwrap().to_string();
            assert!(
                last.starts_with(
                    "the request is not msgpack-numpy: the bytes are not valid msgpack"
                ),
                "{last}"
            );
        }
        other => panic!("expected the error text frame, got {other:?}"),
    }
    match socket.read().unwrap() {
        Message::Close(Some(frame)) => {
            assert_eq!(frame.code, CloseCode::Error);
            assert_eq!(u16::from(frame.code), 1011);
            assert_eq!(
                frame.reason.as_str(),
                "Internal server error. Traceback included in previous frame."
            );
        }
        other => panic!("expected close 1011, got {other:?}"),
    }
}
