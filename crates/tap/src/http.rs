//! The tap's web page (`qmp tap --http ADDR`): a small HTTP/1.1 server on
//! the standard library, serving one page and what it polls.
//!
//! | path | what |
//! |---|---|
//! | `/` | the page (`page.html`, compiled in: no CDN, nothing fetched elsewhere) |
//! | `/runs` | JSON: the runs the tap has heard of, the most recent first |
//! | `/state?run=R` | JSON: the run's latest metrics, roles alive, messages refused |
//! | `/success.svg?run=R`, `/shares.svg?run=R` | the run's charts, drawn here |
//!
//! Only `GET` is served; each connection answers one request and closes.
//! At most [`MAX_CONNECTIONS`] are served at once (others get 503), and a
//! client that does not send its request within [`READ_TIMEOUT`] is dropped,
//! so no browser can make the tap hold more than a few small buffers.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use qmp_report::{Chart, Series};

use crate::board::{Board, RunBoard};

/// Connections served at once.
pub const MAX_CONNECTIONS: usize = 16;
/// Time a client has to send its request.
pub const READ_TIMEOUT: Duration = Duration::from_secs(5);
/// Longest request head read.
const MAX_REQUEST: usize = 8 * 1024;

static PAGE: &str = include_str!("page.html");

/// Serves the page on `addr` until `stop` is set; returns the bound address
/// (`127.0.0.1:0` picks a port) and the server's thread.
pub fn serve(
    addr: &str,
    board: Arc<Mutex<Board>>,
    stop: Arc<AtomicBool>,
) -> std::io::Result<(std::net::SocketAddr, JoinHandle<()>)> {
    let listener = TcpListener::bind(addr)?;
    let bound = listener.local_addr()?;
    listener.set_nonblocking(true)?;
    let busy = Arc::new(AtomicUsize::new(0));
    let thread = std::thread::Builder::new().name("tap-http".into()).spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            match listener.accept() {
                Ok((stream, _)) => {
                    if busy.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
                        busy.fetch_sub(1, Ordering::SeqCst);
                        let _ = respond(&stream, "503 Service Unavailable", "text/plain", b"busy\n");
                        continue;
                    }
                    let (board, done) = (board.clone(), busy.clone());
                    let spawned = std::thread::Builder::new().name("tap-http-conn".into()).spawn(move || {
                        let _ = handle(stream, &board);
                        done.fetch_sub(1, Ordering::SeqCst);
                    });
                    if spawned.is_err() {
                        busy.fetch_sub(1, Ordering::SeqCst);
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(Duration::from_millis(20)),
                Err(e) => {
                    tracing::warn!(error = %e, "tap page: accept failed");
                    std::thread::sleep(Duration::from_millis(200));
                }
            }
        }
    })?;
    Ok((bound, thread))
}

fn handle(mut stream: TcpStream, board: &Mutex<Board>) -> std::io::Result<()> {
    stream.set_nonblocking(false)?;
    stream.set_read_timeout(Some(READ_TIMEOUT))?;
    stream.set_write_timeout(Some(READ_TIMEOUT))?;
    let mut head = Vec::with_capacity(1024);
    let mut buf = [0u8; 1024];
    while !head.windows(4).any(|w| w == b"\r\n\r\n") {
        let n = stream.read(&mut buf)?;
        if n == 0 {
            break;
        }
        head.extend_from_slice(&buf[..n]);
        if head.len() > MAX_REQUEST {
            return respond(
                &stream,
                "431 Request Header Fields Too Large",
                "text/plain",
                b"too large\n",
            );
        }
    }
    let line = String::from_utf8_lossy(&head);
    let mut words = line.lines().next().unwrap_or("").split_whitespace();
    let (method, target) = (words.next().unwrap_or(""), words.next().unwrap_or(""));
    if method != "GET" {
        return respond(&stream, "405 Method Not Allowed", "text/plain", b"GET only\n");
    }
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    let run = param(query, "run");
    let now = Instant::now();
    let json = |v: serde_json::Value| v.to_string().into_bytes();
    let (status, kind, body) = match path {
        "/" | "/index.html" => ("200 OK", "text/html; charset=utf-8", PAGE.as_bytes().to_vec()),
        "/runs" => ("200 OK", "application/json", json(lock(board).runs_json(now))),
        "/state" | "/success.svg" | "/shares.svg" => {
            let b = lock(board);
            match (path, b.run(&run)) {
                (_, None) => (
                    "404 Not Found",
                    "text/plain",
                    format!("no run `{run}` heard of\n").into_bytes(),
                ),
                ("/state", Some(_)) => (
                    "200 OK",
                    "application/json",
                    json(b.state_json(&run, now).unwrap_or_default()),
                ),
                (chart, Some(r)) => {
                    let chart = if chart == "/success.svg" {
                        success_chart(&run, r)
                    } else {
                        shares_chart(&run, r)
                    };
                    drop(b);
                    match chart.to_svg() {
                        Ok(svg) => ("200 OK", "image/svg+xml", svg.into_bytes()),
                        Err(e) => ("500 Internal Server Error", "text/plain", e.into_bytes()),
                    }
                }
            }
        }
        _ => ("404 Not Found", "text/plain", b"not here\n".to_vec()),
    };
    respond(&stream, status, kind, &body)
}

fn lock(board: &Mutex<Board>) -> std::sync::MutexGuard<'_, Board> {
    board.lock().unwrap_or_else(|e| e.into_inner())
}

fn respond(mut stream: &TcpStream, status: &str, kind: &str, body: &[u8]) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n",
        body.len()
    );
    stream.write_all(head.as_bytes())?;
    stream.write_all(body)?;
    stream.flush()
}

/// The value of `key` in a query string (run ids need no decoding beyond this:
/// they are letters, digits, `-` and `_`).
fn param(query: &str, key: &str) -> String {
    query
        .split('&')
        .filter_map(|kv| kv.split_once('='))
        .find(|(k, _)| *k == key)
        .map(|(_, v)| v.to_string())
        .unwrap_or_default()
}

fn title(run: &str, r: &RunBoard, what: &str) -> String {
    match r.what() {
        ("", _) => format!("{run}: {what}"),
        (task, method) => format!("{task}, {method} ({run}): {what}"),
    }
}

/// Test success per cycle.
pub fn success_chart(run: &str, r: &RunBoard) -> Chart {
    Chart {
        title: title(run, r, "test success"),
        x_label: "cycle".into(),
        y_label: "success rate".into(),
        series: vec![Series {
            label: "test success".into(),
            points: r.points().map(|p| (p.cycle as f64, p.success)).collect(),
            band: Vec::new(),
        }],
        y_range: Some((0.0, 1.0)),
    }
}

/// Shares of executed actions per source, one line per source.
pub fn shares_chart(run: &str, r: &RunBoard) -> Chart {
    let mut sources: Vec<String> = Vec::new();
    for p in r.points() {
        for (s, _) in &p.shares {
            if !sources.contains(s) {
                sources.push(s.clone());
            }
        }
    }
    let series = sources
        .iter()
        .map(|s| Series {
            label: s.clone(),
            points: r
                .points()
                .map(|p| {
                    (
                        p.cycle as f64,
                        p.shares.iter().find(|(n, _)| n == s).map_or(0.0, |x| x.1),
                    )
                })
                .collect(),
            band: Vec::new(),
        })
        .collect();
    Chart {
        title: title(run, r, "executed actions by source"),
        x_label: "cycle".into(),
        y_label: "share of actions".into(),
        series,
        y_range: Some((0.0, 1.0)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn get(addr: std::net::SocketAddr, target: &str) -> (String, String) {
        let mut s = TcpStream::connect(addr).unwrap();
        write!(s, "GET {target} HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap();
        let (head, body) = out.split_once("\r\n\r\n").unwrap();
        (head.lines().next().unwrap().to_string(), body.to_string())
    }

    #[test]
    fn serves_the_page_the_runs_the_state_and_the_charts() {
        let board = Arc::new(Mutex::new(Board::default()));
        let now = Instant::now();
        {
            let mut b = board.lock().unwrap();
            b.metrics(
                "qmp/r1/metrics/actor/a",
                br#"{"env_steps_per_s":10,"published":2}"#,
                now,
            );
            let row = |cycle, success_rate| qmp_proto::ProgressRow {
                cycle,
                episodes: 0,
                env_steps: 0,
                success_rate,
                q_loss: 0.0,
                pi_loss: 0.0,
                mean_q: 0.0,
                seconds: 0.0,
                shares: vec![("actor".into(), 1.0)],
                goal_distance: None,
            };
            let reply = qmp_proto::ProgressReply {
                task: "reach".into(),
                method: qmp_proto::Method::Her,
                rows: vec![row(1, 0.2), row(2, 0.6)],
            };
            b.progress("r1", &reply, now);
        }
        let stop = Arc::new(AtomicBool::new(false));
        let (addr, thread) = serve("127.0.0.1:0", board, stop.clone()).unwrap();
        let (status, page) = get(addr, "/");
        assert_eq!(status, "HTTP/1.1 200 OK");
        assert!(page.contains("<html") && !page.contains("http://") && !page.contains("https://"));
        let (_, runs) = get(addr, "/runs");
        assert_eq!(
            serde_json::from_str::<serde_json::Value>(&runs).unwrap()[0]["run"],
            "r1"
        );
        let (_, state) = get(addr, "/state?run=r1");
        let state: serde_json::Value = serde_json::from_str(&state).unwrap();
        assert_eq!(
            (state["points"].as_u64(), state["actors"][0]["id"].as_str()),
            (Some(2), Some("a"))
        );
        let (status, svg) = get(addr, "/success.svg?run=r1");
        assert_eq!(status, "HTTP/1.1 200 OK");
        assert!(svg.contains("<svg") && svg.contains("reach, her (r1): test success"));
        assert!(get(addr, "/shares.svg?run=r1").1.contains(">\nactor\n</text>"));
        assert!(get(addr, "/state?run=nope").0.contains("404"));
        assert!(get(addr, "/nothing").0.contains("404"));
        // Not a request at all, then a POST: answered, and the server goes on.
        let mut junk = TcpStream::connect(addr).unwrap();
        junk.write_all(&[0xff; 100]).unwrap();
        drop(junk);
        let mut post = TcpStream::connect(addr).unwrap();
        write!(post, "POST / HTTP/1.1\r\n\r\n").unwrap();
        let mut out = String::new();
        post.read_to_string(&mut out).unwrap();
        assert!(out.starts_with("HTTP/1.1 405"));
        assert_eq!(get(addr, "/").0, "HTTP/1.1 200 OK");
        stop.store(true, Ordering::Relaxed);
        thread.join().unwrap();
    }
}
