//! The guardian: a small process that stops the robots when the server
//! cannot.
//!
//! The stock e-puck firmware has no command watchdog: a robot keeps its last
//! wheel speeds when commands stop. So whatever ends the server — a panic,
//! an out-of-memory kill, SIGKILL, a power cut of the server's terminal —
//! every robot on a serial or RFCOMM link must still be sent stop. The server
//! starts `swarmrig guardian` as a child process (its own process group, so a
//! Ctrl-C at the terminal reaches only the server) whose standard input is one
//! end of a Unix socket pair. Each time a robot's link connects, the server
//! hands the guardian a duplicate of the link's file descriptor (SCM_RIGHTS)
//! with the bytes of that protocol's stop command; before the link closes
//! that connection it tells the guardian to let go of it. When the socket
//! closes — the kernel closes it however the server ended, and a panic
//! aborts the server at once — the guardian writes stop to every descriptor it
//! holds and exits.
//!
//! What it covers: serial ttys (`/dev/rfcommN`, USB cables) and RFCOMM
//! sockets, for any end of the server process, within a few milliseconds.
//! What it cannot cover: BLE robots (btleplug's connection lives in BlueZ,
//! not in a descriptor; their firmware applies the NUS command timeout
//! instead), the guardian itself being killed with the server (`kill -9` of
//! the whole process group, the machine losing power), and a radio link that
//! is down at that moment. The stock fallback for those is the TV remote (RC5
//! key 5, address 0), which zeroes both wheels (docs/lab-guide.md).

use std::collections::HashMap;
use std::io::{IoSlice, IoSliceMut, Write};
use std::os::fd::{AsFd, AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::net::UnixStream;
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use nix::sys::socket::{recvmsg, sendmsg, ControlMessage, ControlMessageOwned, MsgFlags};

/// Longest message between the server and its guardian.
const MAX_MESSAGE: usize = 4096;

/// How long the guardian tries to write one robot's stop.
const WRITE_LIMIT: Duration = Duration::from_millis(200);

/// A message to the guardian: one line of text, `register HEX-ROBOT HEX-STOP-BYTES`
/// (with a descriptor attached) or `release HEX-ROBOT`.
fn encode(parts: &[&str]) -> Vec<u8> {
    let mut line = parts.join(" ");
    line.push('\n');
    line.into_bytes()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    (0..s.len())
        .step_by(2)
        .map(|i| s.get(i..i + 2).and_then(|h| u8::from_str_radix(h, 16).ok()))
        .collect()
}

/// A pair of connected Unix sockets that keep message boundaries (so a
/// descriptor always travels with its own line).
fn seqpacket_pair() -> std::io::Result<(UnixStream, UnixStream)> {
    use nix::sys::socket::{socketpair, AddressFamily, SockFlag, SockType};
    let (a, b) = socketpair(AddressFamily::Unix, SockType::SeqPacket, None, SockFlag::SOCK_CLOEXEC)
        .map_err(std::io::Error::from)?;
    Ok((UnixStream::from(a), UnixStream::from(b)))
}

/// The server's side: hands descriptors to the guardian.
pub struct Guardian {
    socket: Mutex<UnixStream>,
    /// The guardian process (kept so that it is not left a zombie).
    _child: Mutex<std::process::Child>,
}

static CURRENT: OnceLock<Guardian> = OnceLock::new();

impl Guardian {
    /// Start the guardian process (`swarmrig guardian`, the running binary)
    /// for this process; later calls return the one already started.
    pub fn start() -> std::io::Result<&'static Guardian> {
        if let Some(g) = CURRENT.get() {
            return Ok(g);
        }
        let (ours, theirs) = seqpacket_pair()?;
        let exe = std::env::current_exe()?;
        let child = {
            use std::os::unix::process::CommandExt;
            std::process::Command::new(exe)
                .arg("guardian")
                .stdin(std::process::Stdio::from(OwnedFd::from(theirs)))
                .stdout(std::process::Stdio::null())
                // Its own process group: a Ctrl-C at the terminal is the server's.
                .process_group(0)
                .spawn()?
        };
        tracing::debug!(pid = child.id(), "guardian started");
        let g = Guardian {
            socket: Mutex::new(ours),
            _child: Mutex::new(child),
        };
        Ok(CURRENT.get_or_init(|| g))
    }

    /// The guardian of this process, if one was started.
    pub fn current() -> Option<&'static Guardian> {
        CURRENT.get()
    }

    fn send(&self, line: &[u8], fd: Option<RawFd>) -> std::io::Result<()> {
        let socket = self.socket.lock().unwrap_or_else(|p| p.into_inner());
        let iov = [IoSlice::new(line)];
        let fds = fd.map(|f| [f]);
        let cmsg: Vec<ControlMessage<'_>> = fds.iter().map(|f| ControlMessage::ScmRights(f)).collect();
        sendmsg::<()>(socket.as_raw_fd(), &iov, &cmsg, MsgFlags::empty(), None)
            .map(|_| ())
            .map_err(std::io::Error::from)
    }

    /// Robot `robot`'s link is connected on `fd`; `stop` stops it.
    pub fn register(&self, robot: &str, fd: RawFd, stop: &[u8]) {
        if let Err(e) = self.send(&encode(&["register", &hex(robot.as_bytes()), &hex(stop)]), Some(fd)) {
            tracing::error!(robot, error = %e, "guardian: cannot hand over the link");
        }
    }

    /// Robot `robot`'s link is about to close its connection.
    pub fn release(&self, robot: &str) {
        if let Err(e) = self.send(&encode(&["release", &hex(robot.as_bytes())]), None) {
            tracing::error!(robot, error = %e, "guardian: cannot release the link");
        }
    }
}

/// What the guardian holds for one robot.
struct Held {
    fd: OwnedFd,
    stop: Vec<u8>,
}

/// Write `bytes` to `fd` within [`WRITE_LIMIT`], whatever its blocking mode.
fn write_within(fd: &OwnedFd, bytes: &[u8]) -> std::io::Result<()> {
    let mut file = std::fs::File::from(fd.try_clone()?);
    let flags = nix::fcntl::fcntl(fd.as_raw_fd(), nix::fcntl::FcntlArg::F_GETFL).map_err(std::io::Error::from)?;
    let nonblocking = nix::fcntl::OFlag::from_bits_truncate(flags) | nix::fcntl::OFlag::O_NONBLOCK;
    let _ = nix::fcntl::fcntl(fd.as_raw_fd(), nix::fcntl::FcntlArg::F_SETFL(nonblocking));
    let deadline = Instant::now() + WRITE_LIMIT;
    let mut rest = bytes;
    while !rest.is_empty() {
        match file.write(rest) {
            Ok(n) => rest = &rest[n..],
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock && Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(2));
            }
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// The guardian process: serve the server on `socket` until it closes or
/// asks for the stop, then stop every robot held. Returns how many stops
/// were written.
pub fn serve(socket: UnixStream) -> usize {
    let mut held: HashMap<String, Held> = HashMap::new();
    let mut buf = vec![0u8; MAX_MESSAGE];
    loop {
        let mut space = nix::cmsg_space!([RawFd; 4]);
        let mut iov = [IoSliceMut::new(&mut buf)];
        let got = recvmsg::<()>(socket.as_raw_fd(), &mut iov, Some(&mut space), MsgFlags::empty());
        let (n, fds) = match got {
            Ok(msg) if msg.bytes > 0 => {
                let mut fds = Vec::new();
                if let Ok(cmsgs) = msg.cmsgs() {
                    for c in cmsgs {
                        if let ControlMessageOwned::ScmRights(received) = c {
                            // SAFETY: descriptors received with SCM_RIGHTS are new and ours.
                            fds.extend(received.into_iter().map(|f| unsafe { OwnedFd::from_raw_fd(f) }));
                        }
                    }
                }
                (msg.bytes, fds)
            }
            // The server is gone (or the socket failed): stop everything.
            _ => break,
        };
        let text = String::from_utf8_lossy(&buf[..n]).into_owned();
        let mut fds = fds.into_iter();
        for line in text.lines() {
            let words: Vec<&str> = line.split(' ').collect();
            match words[..] {
                ["register", robot, stop] => match (fds.next(), unhex(stop)) {
                    (Some(fd), Some(stop)) => {
                        held.insert(robot.to_string(), Held { fd, stop });
                    }
                    _ => say(&format!("guardian: malformed register for {robot}")),
                },
                ["release", robot] => {
                    held.remove(robot);
                }
                _ => say(&format!("guardian: unknown message {line:?}")),
            }
        }
    }
    let mut written = 0;
    for (robot, h) in &held {
        match write_within(&h.fd, &h.stop) {
            Ok(()) => written += 1,
            Err(e) => {
                let name = unhex(robot).map(|b| String::from_utf8_lossy(&b).into_owned());
                say(&format!(
                    "guardian: stop for {} not written: {e}",
                    name.as_deref().unwrap_or(robot)
                ));
            }
        }
    }
    say(&format!(
        "guardian: server gone; stop sent to {written} of {} robots",
        held.len()
    ));
    written
}

/// Report on stderr, never failing: a closed terminal must not stop the guardian mid-stop.
fn say(line: &str) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// Serve as the guardian on standard input (the `swarmrig guardian` subcommand).
pub fn serve_stdin() -> usize {
    let stdin = std::io::stdin();
    let fd = stdin.as_fd().try_clone_to_owned();
    match fd {
        Ok(fd) => serve(UnixStream::from(fd)),
        Err(e) => {
            say(&format!("guardian: no socket on standard input: {e}"));
            0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    #[test]
    fn stop_bytes_survive_the_message_encoding() {
        for stop in [b"S\r".to_vec(), vec![0xBC, 0, 0, 0, 0, 0xBB, 0x00]] {
            assert_eq!(unhex(&hex(&stop)), Some(stop));
        }
        assert_eq!(unhex("zz"), None);
    }

    #[test]
    fn the_guardian_writes_every_held_stop_when_the_server_is_gone() {
        let (server, guardian) = seqpacket_pair().unwrap();
        let worker = std::thread::spawn(move || serve(guardian));
        // Two "links": socket pairs whose far ends play the robots.
        let (a_near, mut a_far) = UnixStream::pair().unwrap();
        let (b_near, mut b_far) = UnixStream::pair().unwrap();
        let (c_near, mut c_far) = UnixStream::pair().unwrap();
        let g = Guardian {
            socket: Mutex::new(server),
            _child: Mutex::new(std::process::Command::new("true").spawn().unwrap()),
        };
        g.register("robot a", a_near.as_raw_fd(), b"S\r");
        g.register("b", b_near.as_raw_fd(), &[0xBC, 0, 0, 0, 0, 0xBB, 0x00]);
        g.register("c", c_near.as_raw_fd(), b"S\r");
        g.release("c");
        // The server's own descriptors close; the guardian holds duplicates.
        drop((a_near, b_near, c_near));
        drop(g);
        assert_eq!(worker.join().unwrap(), 2);
        let mut got = Vec::new();
        a_far.read_to_end(&mut got).unwrap();
        assert_eq!(got, b"S\r");
        got.clear();
        b_far.read_to_end(&mut got).unwrap();
        assert_eq!(got, [0xBC, 0, 0, 0, 0, 0xBB, 0x00]);
        got.clear();
        c_far.read_to_end(&mut got).unwrap();
        assert!(got.is_empty(), "a released link is not touched");
    }
}
