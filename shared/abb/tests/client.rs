//! The tokio clients over real TCP on loopback against scripted peers: the replies and
//! streams a real controller should never send (garbage, silence, split frames). The
//! clients against the emulator are tested in `layerguard-sim-robot`.

use std::time::Duration;

use layerguard_abb::logger::encode_raw_frame;
use layerguard_abb::{
    ClientError, ClientOptions, CommandClient, JointsDeg, LoggerClient, LoggerFormat, LoggerFrame,
    LoggerItem, ReplyError,
};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpListener;
use tokio::time::timeout;

const LIMIT: Duration = Duration::from_secs(5);

fn options(reply_timeout: Duration) -> ClientOptions {
    ClientOptions {
        connect_timeout: LIMIT,
        reply_timeout,
    }
}

/// A peer that answers the first request with `reply` and then keeps the socket open
/// until the client goes.
async fn scripted(reply: &'static [u8]) -> std::net::SocketAddr {
    scripted_in_pieces(vec![reply]).await
}

/// [`scripted`], the reply sent in `pieces` 5 ms apart (one reply split across reads).
async fn scripted_in_pieces(pieces: Vec<&'static [u8]>) -> std::net::SocketAddr {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move {
        let (mut sock, _) = listener.accept().await.unwrap();
        let mut buf = [0u8; 80];
        let n = sock.read(&mut buf).await.unwrap();
        assert!(n > 0);
        for (i, piece) in pieces.iter().enumerate() {
            if i > 0 {
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            sock.write_all(piece).await.unwrap();
            sock.flush().await.unwrap();
        }
        // Hold the connection until the client closes it.
        while sock.read(&mut buf).await.is_ok_and(|n| n > 0) {}
    });
    addr
}

#[tokio::test]
async fn garbage_reply_is_a_typed_error_carrying_the_bytes() {
    let addr = scripted(b"\xde\xad\xbe\xef garbage").await;
    let mut client = CommandClient::connect(addr, options(LIMIT)).await.unwrap();
    let err = timeout(LIMIT, client.ping()).await.unwrap().unwrap_err();
    match err {
        ClientError::Reply(ReplyError::Malformed { code: 0, raw, .. }) => {
            assert_eq!(raw.0, b"\xde\xad\xbe\xef garbage");
        }
        other => panic!("expected a malformed reply, got {other:?}"),
    }
    // The connection is out of step now: no request goes out on it any more.
    let again = timeout(LIMIT, client.ping()).await.unwrap();
    assert!(matches!(again, Err(ClientError::OutOfStep)), "{again:?}");
}

#[tokio::test]
async fn a_reply_for_another_request_is_unexpected() {
    let addr = scripted(b"0 0 ").await;
    let mut client = CommandClient::connect(addr, options(LIMIT)).await.unwrap();
    let err = timeout(LIMIT, client.get_joints())
        .await
        .unwrap()
        .unwrap_err();
    assert!(
        matches!(&err, ClientError::Reply(ReplyError::UnexpectedCode { expected: 4, raw }) if raw.0 == b"0 0 "),
        "{err:?}"
    );
}

#[tokio::test]
async fn a_reply_split_after_a_number_is_read_whole() {
    // "4 1 10 20 30 40 50 6" parses as six joints; the server's "0.5" comes in a second
    // read: the reply is 60.5, not 6.
    let addr = scripted_in_pieces(vec![b"4 1 10 20 30 40 50 6", b"0.5"]).await;
    let mut client = CommandClient::connect(addr, options(LIMIT)).await.unwrap();
    let j = timeout(LIMIT, client.get_joints()).await.unwrap().unwrap();
    assert_eq!(j, JointsDeg([10.0, 20.0, 30.0, 40.0, 50.0, 60.5]));
}

#[tokio::test]
async fn an_incomplete_reply_times_out_with_what_arrived() {
    let addr = scripted(b"4 1 10 20").await;
    let mut client = CommandClient::connect(addr, options(Duration::from_millis(200)))
        .await
        .unwrap();
    let err = timeout(LIMIT, client.get_joints())
        .await
        .unwrap()
        .unwrap_err();
    match err {
        ClientError::Timeout {
            code: 4, partial, ..
        } => assert_eq!(partial.0, b"4 1 10 20"),
        other => panic!("expected a timeout, got {other:?}"),
    }
}

#[tokio::test]
async fn close_waits_for_the_server_to_hang_up() {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let server = tokio::spawn(async move {
        let (mut sock, _) = listener.accept().await.unwrap();
        let mut buf = [0u8; 80];
        let n = sock.read(&mut buf).await.unwrap();
        // The module answers 99 by closing, not with a reply.
        buf[..n].to_vec()
    });
    let client = CommandClient::connect(addr, options(LIMIT)).await.unwrap();
    timeout(LIMIT, client.close()).await.unwrap().unwrap();
    assert_eq!(timeout(LIMIT, server).await.unwrap().unwrap(), b"99 #");
}

/// A logger peer that writes frames and garbage one byte per write, so they arrive over
/// many reads: the client still yields every frame in order, and the garbage once.
#[tokio::test]
async fn logger_frames_split_over_many_reads() {
    let frames: Vec<(JointsDeg, Option<[f64; 2]>)> = (0..20)
        .map(|i| {
            let j = JointsDeg(std::array::from_fn(|k| f64::from(i * 10 + k as i32) * 0.5));
            (j, (i % 2 == 0).then_some([f64::from(i), -45.0]))
        })
        .collect();
    let mut stream: Vec<u8> = Vec::new();
    for (n, (j, p)) in frames.iter().enumerate() {
        stream.extend(encode_raw_frame(j, *p));
        if n == 9 {
            stream.extend(b"\x07junk\xff");
        }
    }
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move {
        let (mut sock, _) = listener.accept().await.unwrap();
        sock.set_nodelay(true).unwrap();
        for b in stream {
            sock.write_all(&[b]).await.unwrap();
        }
    });

    let mut client = LoggerClient::connect(addr, LoggerFormat::Raw, LIMIT)
        .await
        .unwrap();
    let mut got = Vec::new();
    let mut skipped = Vec::new();
    loop {
        match timeout(LIMIT, client.next()).await.unwrap() {
            Ok(LoggerItem::Frame(f)) => {
                assert!(
                    f.received_ns > 1_700_000_000_000_000_000,
                    "wall clock stamp"
                );
                got.push(f.frame);
            }
            Ok(LoggerItem::Skipped(b)) => skipped.extend(b.0),
            Err(ClientError::Closed { partial }) => {
                assert!(partial.0.is_empty());
                break;
            }
            Err(e) => panic!("{e}"),
        }
    }
    let expected: Vec<LoggerFrame> = frames
        .into_iter()
        .map(|(joints, positioner_deg)| LoggerFrame::Joints {
            joints,
            positioner_deg,
        })
        .collect();
    assert_eq!(got, expected);
    assert_eq!(skipped, b"\x07junk\xff");
    assert_eq!(client.stats().frames, 20);
    assert_eq!(client.stats().skipped_bytes, 6);
}

#[tokio::test]
async fn a_silent_logger_link_is_given_up_and_made_again() {
    // A peer that sends one frame on each connection and then nothing, its socket open: a
    // half-open link looks like this from the client.
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move {
        let mut held = Vec::new();
        while let Ok((mut sock, _)) = listener.accept().await {
            let frame = encode_raw_frame(&JointsDeg([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), None);
            sock.write_all(&frame).await.unwrap();
            held.push(sock);
        }
    });
    let backoff = layerguard_abb::client::Backoff {
        initial: Duration::from_millis(50),
        max: Duration::from_millis(100),
    };
    let mut logger = layerguard_abb::client::ReconnectingLogger::new(
        addr.to_string(),
        LoggerFormat::Raw,
        backoff,
        LIMIT,
    )
    .with_silence_timeout(Duration::from_millis(300));
    use layerguard_abb::client::LoggerEvent;
    let mut events = Vec::new();
    // Connected, a frame, silence given up, connected again, a frame: in well under LIMIT.
    while events.len() < 5 {
        let e = timeout(LIMIT, logger.next_event()).await.expect("an event");
        events.push(match e {
            LoggerEvent::Connected { .. } => "connected",
            LoggerEvent::Frame(_) => "frame",
            LoggerEvent::Disconnected {
                error: ClientError::Silent(_),
            } => "silent",
            other => panic!("{other:?}"),
        });
    }
    assert_eq!(
        events,
        ["connected", "frame", "silent", "connected", "frame"]
    );
}
