//! The small HTTP/1.x server every endpoint of layerguard uses: the services' `/metrics` and
//! `/health`, and `layerguard alert-inbox`, the webhook listener alerts are posted to.
//!
//! One request per connection, then the answer and close. The head is bounded to 16 KiB and
//! the body to what the caller allows (`Content-Length` only: a chunked body is refused with
//! 411), both read within 5 s: a slow, huge or malformed request gets a 4xx or a closed
//! socket, never a task that waits for ever.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

use crate::Shutdown;

/// Longest request head read.
pub const MAX_HEAD: usize = 16 * 1024;
/// Time to read a whole request.
pub const READ_TIMEOUT: Duration = Duration::from_secs(5);

/// One request, as the handler sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    /// `GET`, `POST`, ...
    pub method: String,
    /// The target without its query string.
    pub path: String,
    /// The body (empty without `Content-Length`).
    pub body: Vec<u8>,
}

/// One answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Response {
    /// Status line after the version, e.g. `200 OK`.
    pub status: &'static str,
    /// `Content-Type`.
    pub content_type: &'static str,
    /// The body (not sent for `HEAD`).
    pub body: Vec<u8>,
}

impl Response {
    /// A `text/plain` answer.
    pub fn text(status: &'static str, body: impl Into<Vec<u8>>) -> Self {
        Self {
            status,
            content_type: "text/plain; charset=utf-8",
            body: body.into(),
        }
    }
}

/// Binds an endpoint (port 0 picks a free port; the bound address is returned).
pub async fn bind(addr: SocketAddr) -> std::io::Result<(TcpListener, SocketAddr)> {
    let l = TcpListener::bind(addr).await?;
    let a = l.local_addr()?;
    Ok((l, a))
}

/// Answers every connection on `listener` with `handler` until `shutdown`. Bodies longer
/// than `max_body` bytes are refused with 413 before the handler sees them.
pub async fn serve<F>(listener: TcpListener, shutdown: Shutdown, max_body: usize, handler: F)
where
    F: Fn(Request) -> Response + Send + Sync + 'static,
{
    let handler = Arc::new(handler);
    loop {
        let accepted = tokio::select! {
            _ = shutdown.wait() => return,
            a = listener.accept() => a,
        };
        match accepted {
            Ok((stream, peer)) => {
                let handler = handler.clone();
                tokio::spawn(async move {
                    if let Err(e) = exchange(stream, max_body, &*handler).await {
                        tracing::debug!("An HTTP request from {peer} failed: {e}.");
                    }
                });
            }
            Err(e) => {
                tracing::warn!("An HTTP endpoint could not accept a connection: {e}.");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
}

/// What reading a request gave.
enum Read {
    Request(Request),
    /// Answer this and close.
    Refuse(Response),
    /// The peer closed or sent no complete head: close without an answer.
    Nothing,
}

async fn exchange<F>(mut stream: TcpStream, max_body: usize, handler: &F) -> std::io::Result<()>
where
    F: Fn(Request) -> Response,
{
    let read = tokio::time::timeout(READ_TIMEOUT, read_request(&mut stream, max_body))
        .await
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::TimedOut, "request timed out"))??;
    let (method, response) = match read {
        Read::Nothing => return Ok(()),
        Read::Refuse(r) => (String::new(), r),
        Read::Request(req) => (req.method.clone(), handler(req)),
    };
    let mut out = format!(
        "HTTP/1.1 {}\r\nContent-Type: {}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        response.status,
        response.content_type,
        response.body.len()
    )
    .into_bytes();
    if method != "HEAD" {
        out.extend_from_slice(&response.body);
    }
    stream.write_all(&out).await?;
    stream.shutdown().await
}

async fn read_request(stream: &mut TcpStream, max_body: usize) -> std::io::Result<Read> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 4096];
    let end = loop {
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            return Ok(Read::Nothing);
        }
        buf.extend_from_slice(&chunk[..n]);
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            break i;
        }
        if buf.len() > MAX_HEAD {
            return Ok(Read::Refuse(Response::text(
                "431 Request Header Fields Too Large",
                "request head over 16 KiB\n",
            )));
        }
    };
    let head = String::from_utf8_lossy(&buf[..end]).into_owned();
    let mut lines = head.lines();
    let mut words = lines.next().unwrap_or_default().split_whitespace();
    let (method, target) = (
        words.next().unwrap_or_default().to_owned(),
        words.next().unwrap_or_default(),
    );
    let path = target.split('?').next().unwrap_or_default().to_owned();
    let mut length = 0usize;
    for line in lines {
        let Some((name, value)) = line.split_once(':') else {
            continue;
        };
        let (name, value) = (name.trim(), value.trim());
        if name.eq_ignore_ascii_case("transfer-encoding") && !value.eq_ignore_ascii_case("identity")
        {
            return Ok(Read::Refuse(Response::text(
                "411 Length Required",
                "send the body with Content-Length\n",
            )));
        }
        if name.eq_ignore_ascii_case("content-length") {
            match value.parse() {
                Ok(n) => length = n,
                Err(_) => {
                    return Ok(Read::Refuse(Response::text(
                        "400 Bad Request",
                        "Content-Length is no number\n",
                    )));
                }
            }
        }
    }
    if length > max_body {
        return Ok(Read::Refuse(Response::text(
            "413 Content Too Large",
            format!("bodies up to {max_body} bytes\n"),
        )));
    }
    let mut body = buf.split_off(end + 4);
    while body.len() < length {
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            return Ok(Read::Refuse(Response::text(
                "400 Bad Request",
                "the body ended before Content-Length\n",
            )));
        }
        body.extend_from_slice(&chunk[..n]);
    }
    body.truncate(length);
    Ok(Read::Request(Request { method, path, body }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sends `pieces` 50 ms apart (then half-closes when `half_close`) and reads the answer.
    async fn exchange(addr: SocketAddr, pieces: &[&[u8]], half_close: bool) -> String {
        let mut s = TcpStream::connect(addr).await.expect("connect");
        for (i, piece) in pieces.iter().enumerate() {
            if i > 0 {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            s.write_all(piece).await.expect("send");
        }
        if half_close {
            s.shutdown().await.expect("half-close");
        }
        let mut out = String::new();
        s.read_to_string(&mut out).await.expect("read");
        out
    }

    async fn send(addr: SocketAddr, raw: &[u8]) -> String {
        exchange(addr, &[raw], false).await
    }

    async fn echo_server(max_body: usize) -> (SocketAddr, Shutdown) {
        let (l, addr) = bind(SocketAddr::from(([127, 0, 0, 1], 0)))
            .await
            .expect("bind");
        let stop = Shutdown::new();
        tokio::spawn(serve(l, stop.clone(), max_body, |r: Request| {
            Response::text(
                "200 OK",
                format!(
                    "{} {} {}",
                    r.method,
                    r.path,
                    String::from_utf8_lossy(&r.body)
                ),
            )
        }));
        (addr, stop)
    }

    #[tokio::test]
    async fn a_post_body_reaches_the_handler_whole_even_in_pieces() {
        let (addr, stop) = echo_server(64).await;
        let r = send(
            addr,
            b"POST /pager?x=1 HTTP/1.1\r\nHost: x\r\nContent-Length: 11\r\n\r\nhello world",
        )
        .await;
        assert!(r.starts_with("HTTP/1.1 200 OK"), "{r}");
        assert!(r.ends_with("POST /pager hello world"), "{r}");
        // The body in a second packet, after the head.
        let head: &[u8] = b"POST /a HTTP/1.1\r\ncontent-length: 3\r\n\r\n";
        let out = exchange(addr, &[head, b"abc"], false).await;
        assert!(out.ends_with("POST /a abc"), "{out}");
        stop.trigger();
    }

    #[tokio::test]
    async fn oversized_chunked_short_and_garbled_requests_are_refused() {
        let (addr, stop) = echo_server(8).await;
        let r = send(
            addr,
            b"POST / HTTP/1.1\r\nContent-Length: 9\r\n\r\n123456789",
        )
        .await;
        assert!(r.starts_with("HTTP/1.1 413"), "{r}");
        let r = send(
            addr,
            b"POST / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n3\r\nabc\r\n0\r\n\r\n",
        )
        .await;
        assert!(r.starts_with("HTTP/1.1 411"), "{r}");
        let r = send(addr, b"POST / HTTP/1.1\r\nContent-Length: x\r\n\r\n").await;
        assert!(r.starts_with("HTTP/1.1 400"), "{r}");
        // The peer half-closes before the body is complete.
        let out = exchange(
            addr,
            &[b"POST / HTTP/1.1\r\nContent-Length: 5\r\n\r\nab"],
            true,
        )
        .await;
        assert!(out.starts_with("HTTP/1.1 400"), "{out}");
        let mut huge = b"GET / HTTP/1.1\r\nX: ".to_vec();
        huge.resize(MAX_HEAD + 100, b'a');
        let out = send(addr, &huge).await;
        assert!(out.starts_with("HTTP/1.1 431"), "{out}");
        // After all that the server still answers.
        let r = send(addr, b"GET /ok HTTP/1.1\r\n\r\n").await;
        assert!(r.ends_with("GET /ok "), "{r}");
        stop.trigger();
    }
}
