//! A stand-in network camera: an MJPEG stream over HTTP served in real
//! time, as mjpg-streamer's output_http plugin serves it
//! (jacksonliam/mjpg-streamer, plugins/output_http/httpd.c `send_stream`,
//! headers from httpd.h): one `multipart/x-mixed-replace;
//! boundary=boundarydonotcross` response, each frame a part with
//! `Content-Type`, `Content-Length` and `X-Timestamp`, the boundary sent
//! after each frame.

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use opencv::core::Vector;
use opencv::prelude::*;
use opencv::{imgcodecs, videoio};

use crate::common::path;

/// JPEG-encode an image as a camera would send it.
pub fn jpeg(image: &opencv::core::Mat) -> Vec<u8> {
    let mut out = Vector::<u8>::new();
    imgcodecs::imencode(
        ".jpg",
        image,
        &mut out,
        &Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 95]),
    )
    .unwrap();
    out.to_vec()
}

/// Chessboard views rendered through the default scenario's camera into
/// `dir`, each repeated for `hold` at the stream's rate (held still, as a
/// person holding a board would).
pub fn held_views(dir: &std::path::Path, n: usize, hold: Duration) -> Vec<Vec<u8>> {
    let out = crate::common::swarmrig(&[
        "fixture",
        "chessboard",
        "--scenario",
        "fixtures/scenarios/default.toml",
        "--out",
        dir.to_str().unwrap(),
        "--views",
        &n.to_string(),
    ]);
    assert!(out.status.success(), "{}", crate::common::stderr(&out));
    let repeat = (hold.as_secs_f64() * FPS).round() as usize;
    let mut frames = Vec::new();
    for k in 0..n {
        let file = dir.join(format!("view_{k:02}.png"));
        let image = imgcodecs::imread(file.to_str().unwrap(), imgcodecs::IMREAD_COLOR).unwrap();
        frames.extend(std::iter::repeat_n(jpeg(&image), repeat));
    }
    frames
}

/// What the stream does, in order.
#[derive(Debug, Clone, Copy)]
pub enum Phase {
    /// Frames at 30 fps for this long.
    Play(Duration),
    /// This many frames back to back, as fast as the socket takes them.
    Burst(usize),
    /// Nothing for this long, the connection held open.
    Pause(Duration),
}

pub const FPS: f64 = 30.0;

/// The bundled footage's frames as JPEGs, played forwards then backwards so
/// that the robots never jump.
pub fn footage() -> Vec<Vec<u8>> {
    let mut cap =
        videoio::VideoCapture::from_file(path("fixtures/default/video.avi").to_str().unwrap(), videoio::CAP_ANY)
            .unwrap();
    let mut frames = Vec::new();
    let mut image = opencv::core::Mat::default();
    while cap.read(&mut image).unwrap() && !image.empty() {
        let mut jpeg = Vector::<u8>::new();
        imgcodecs::imencode(
            ".jpg",
            &image,
            &mut jpeg,
            &Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 90]),
        )
        .unwrap();
        frames.push(jpeg.to_vec());
    }
    assert!(frames.len() > 10, "the fixture video has frames");
    let back: Vec<Vec<u8>> = frames[1..frames.len() - 1].iter().rev().cloned().collect();
    frames.extend(back);
    frames
}

/// Serve the first client still connected the phases, then close the connection and stop
/// listening (the camera is unplugged); the frames sent (fewer when the
/// client hangs up).
pub fn serve(listener: TcpListener, frames: Vec<Vec<u8>>, phases: Vec<Phase>) -> u64 {
    // A client that hung up while queued on the listener (presumably an
    // earlier command that tried the camera while no server ran, and gave
    // up) is skipped: mjpg-streamer accepts every client and serves each on
    // its own thread (plugins/output_http/httpd.c `server_thread`), so a dead
    // one never holds the stream from a live one.
    let conn = loop {
        let (conn, _) = listener.accept().unwrap();
        let mut reader = BufReader::new(conn.try_clone().unwrap());
        let mut line = String::new();
        let complete = loop {
            line.clear();
            match reader.read_line(&mut line) {
                Ok(0) | Err(_) => break false,
                Ok(_) if line == "\r\n" => break true,
                Ok(_) => {}
            }
        };
        // A client that gave up while queued has closed its end: EOF now.
        conn.set_nonblocking(true).unwrap();
        let gone = matches!(conn.peek(&mut [0u8; 1]), Ok(0));
        conn.set_nonblocking(false).unwrap();
        if complete && !gone {
            break conn;
        }
    };
    let mut conn: TcpStream = conn;
    conn.write_all(
        b"HTTP/1.0 200 OK\r\nAccess-Control-Allow-Origin: *\r\nConnection: close\r\nServer: MJPG-Streamer/0.2\r\n\
          Cache-Control: no-store, no-cache, must-revalidate, pre-check=0, post-check=0, max-age=0\r\n\
          Pragma: no-cache\r\nExpires: Mon, 3 Jan 2000 12:34:56 GMT\r\n\
          Content-Type: multipart/x-mixed-replace;boundary=boundarydonotcross\r\n\r\n--boundarydonotcross\r\n",
    )
    .unwrap();
    let mut sent = 0u64;
    let mut send = |conn: &mut TcpStream| {
        let jpeg = &frames[sent as usize % frames.len()];
        let now = SystemTime::now().duration_since(UNIX_EPOCH).unwrap();
        let head = format!(
            "Content-Type: image/jpeg\r\nContent-Length: {}\r\nX-Timestamp: {}.{:06}\r\n\r\n",
            jpeg.len(),
            now.as_secs(),
            now.subsec_micros()
        );
        let ok = conn.write_all(head.as_bytes()).is_ok()
            && conn.write_all(jpeg).is_ok()
            && conn.write_all(b"\r\n--boundarydonotcross\r\n").is_ok();
        sent += 1;
        ok
    };
    let period = Duration::from_secs_f64(1.0 / FPS);
    for phase in phases {
        match phase {
            Phase::Play(d) => {
                let start = Instant::now();
                let mut due = start;
                while due < start + d {
                    if let Some(w) = due.checked_duration_since(Instant::now()) {
                        std::thread::sleep(w);
                    }
                    if !send(&mut conn) {
                        return sent;
                    }
                    due += period;
                }
            }
            Phase::Burst(n) => {
                for _ in 0..n {
                    if !send(&mut conn) {
                        return sent;
                    }
                }
            }
            Phase::Pause(d) => std::thread::sleep(d),
        }
    }
    drop(listener);
    let _ = conn.shutdown(std::net::Shutdown::Both);
    sent
}
