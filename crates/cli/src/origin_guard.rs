//! The live server's front door: a WebSocket upgrade whose `Origin` is a web page not on the
//! allowed list is refused before it reaches the Foxglove server.
//!
//! A browser lets any page open a WebSocket to `ws://127.0.0.1:8765` and says which page in
//! the `Origin` header; the server must refuse it, or any site open in the user's browser reads
//! the robot's telemetry. The `foxglove` crate (0.25 here, and 0.30.3, the newest release
//! when this was written) checks no origin, so tinydt listens itself, reads the request's
//! head, and forwards allowed connections to the Foxglove server on a loopback port of its
//! own. Clients that are not browsers (Foxglove's desktop app, a Node or Python client) send no
//! `Origin` and are let through.

use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Origins let through by default: the Foxglove web app's.
pub const DEFAULT_ORIGINS: [&str; 2] = ["https://app.foxglove.dev", "https://studio.foxglove.dev"];

/// The longest request head read before deciding (a browser's upgrade is well under 2 KiB).
const MAX_HEAD: usize = 16 << 10;

/// The `Origin` header of an HTTP request head (`None` when it has none), or `Err` when the
/// head is not a request's.
pub fn origin_of(head: &[u8]) -> Result<Option<String>, &'static str> {
    let text = std::str::from_utf8(head).map_err(|_| "not text")?;
    let mut lines = text.split("\r\n");
    let request = lines.next().ok_or("empty")?;
    if !request.starts_with("GET ") {
        return Err("not a GET request");
    }
    let mut origin = None;
    for line in lines.take_while(|l| !l.is_empty()) {
        let (name, value) = line.split_once(':').ok_or("a header line without `:`")?;
        if name.trim().eq_ignore_ascii_case("origin") {
            if origin.is_some() {
                return Err("two Origin headers");
            }
            origin = Some(value.trim().to_string());
        }
    }
    Ok(origin)
}

/// Whether a request from `origin` may connect: no origin (not a browser), or one of `allowed`
/// exactly (scheme, host and port, as browsers send it).
pub fn allowed(origin: Option<&str>, allowed: &[String]) -> bool {
    match origin {
        None => true,
        Some(o) => allowed.iter().any(|a| a.trim_end_matches('/') == o),
    }
}

/// A listener on the user's address forwarding allowed connections to `backend`.
#[derive(Debug)]
pub struct OriginGuard {
    stop: Arc<AtomicBool>,
    port: u16,
}

impl OriginGuard {
    /// Listens on `listener`; every connection whose `Origin` passes `origins` goes to
    /// `127.0.0.1:backend`. Refusals are reported once per origin through `on_refused`.
    pub fn start(
        listener: TcpListener,
        backend: u16,
        origins: Vec<String>,
        on_refused: impl Fn(&str) + Send + Sync + 'static,
    ) -> std::io::Result<OriginGuard> {
        let port = listener.local_addr()?.port();
        listener.set_nonblocking(true)?;
        let stop = Arc::new(AtomicBool::new(false));
        let stopped = stop.clone();
        let shared = Arc::new((
            origins,
            on_refused,
            std::sync::Mutex::new(Vec::<String>::new()),
        ));
        std::thread::Builder::new()
            .name("live-origin-guard".into())
            .spawn(move || {
                while !stopped.load(Ordering::Relaxed) {
                    match listener.accept() {
                        Ok((client, _)) => {
                            let shared = shared.clone();
                            std::thread::spawn(move || {
                                let (origins, on_refused, told) = &*shared;
                                let refused = |o: &str| {
                                    let mut told = told.lock().unwrap_or_else(|e| e.into_inner());
                                    if !told.iter().any(|t| t == o) {
                                        told.push(o.to_string());
                                        on_refused(o);
                                    }
                                };
                                let _ = serve(client, backend, origins, &refused);
                            });
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                            std::thread::sleep(Duration::from_millis(20));
                        }
                        Err(_) => std::thread::sleep(Duration::from_millis(20)),
                    }
                }
            })?;
        Ok(OriginGuard { stop, port })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }
}

impl Drop for OriginGuard {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// One connection: its head read and checked, then forwarded both ways until either side ends.
fn serve(
    mut client: TcpStream,
    backend: u16,
    origins: &[String],
    refused: &dyn Fn(&str),
) -> std::io::Result<()> {
    client.set_nonblocking(false)?;
    client.set_read_timeout(Some(Duration::from_secs(10)))?;
    let mut head = Vec::new();
    let mut buf = [0u8; 2048];
    let end = loop {
        let n = client.read(&mut buf)?;
        if n == 0 {
            return Ok(());
        }
        head.extend_from_slice(&buf[..n]);
        if let Some(i) = head.windows(4).position(|w| w == b"\r\n\r\n") {
            break i + 4;
        }
        if head.len() > MAX_HEAD {
            return reply(&mut client, "431 Request Header Fields Too Large");
        }
    };
    match origin_of(&head[..end]) {
        Err(_) => return reply(&mut client, "400 Bad Request"),
        Ok(origin) if !allowed(origin.as_deref(), origins) => {
            refused(origin.as_deref().unwrap_or_default());
            return reply(&mut client, "403 Forbidden");
        }
        Ok(_) => {}
    }
    client.set_read_timeout(None)?;
    let mut server = TcpStream::connect(("127.0.0.1", backend))?;
    server.write_all(&head)?;
    let (mut from_client, mut to_server) = (client.try_clone()?, server.try_clone()?);
    let upstream = std::thread::spawn(move || {
        let _ = std::io::copy(&mut from_client, &mut to_server);
        let _ = to_server.shutdown(Shutdown::Write);
    });
    let _ = std::io::copy(&mut server, &mut client);
    let _ = client.shutdown(Shutdown::Both);
    let _ = upstream.join();
    Ok(())
}

fn reply(client: &mut TcpStream, status: &str) -> std::io::Result<()> {
    let body = "tinydt --live refuses this connection: its Origin is not an allowed page (see --live-origin)\n";
    write!(
        client,
        "HTTP/1.1 {status}\r\nContent-Type: text/plain\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )?;
    // Close our side, then let the client close its own: a socket closed with bytes unread
    // would reset the connection and could take the answer with it.
    client.shutdown(Shutdown::Write)?;
    client.set_read_timeout(Some(Duration::from_secs(2)))?;
    let mut rest = [0u8; 1024];
    while matches!(client.read(&mut rest), Ok(n) if n > 0) {}
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const UPGRADE: &str = "GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\nUpgrade: websocket\r\n\
                           Connection: Upgrade\r\nSec-WebSocket-Key: x\r\n";

    #[test]
    fn origins_are_read_from_the_request_head() {
        let head = |extra: &str| format!("{UPGRADE}{extra}\r\n");
        assert_eq!(origin_of(head("").as_bytes()), Ok(None));
        assert_eq!(
            origin_of(head("origin: https://evil.example\r\n").as_bytes()),
            Ok(Some("https://evil.example".into()))
        );
        assert!(origin_of(head("Origin: a\r\nOrigin: b\r\n").as_bytes()).is_err());
        assert!(origin_of(b"POST / HTTP/1.1\r\n\r\n").is_err());
        assert!(origin_of(b"\xff\xfe").is_err());
    }

    #[test]
    fn only_listed_pages_and_non_browsers_pass() {
        let list: Vec<String> = DEFAULT_ORIGINS.iter().map(|s| s.to_string()).collect();
        assert!(allowed(None, &list));
        assert!(allowed(Some("https://app.foxglove.dev"), &list));
        assert!(!allowed(
            Some("https://app.foxglove.dev.evil.example"),
            &list
        ));
        assert!(!allowed(Some("http://localhost:3000"), &list));
        assert!(!allowed(Some("null"), &list));
    }
}
