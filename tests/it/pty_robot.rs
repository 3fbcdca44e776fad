//! A simulated e-puck on the other end of a pseudo-terminal, for the serial
//! link's tests: it answers with the published firmware's bytes
//! (`swarmrig::link::protocol::firmware`, modelled on GCtronic's
//! `e-puck2_main-processor/src/epuck1x/Asercom2.c` and York Robotics Lab's
//! `e-puck_mplabx_master/.../Asercom.c`), and can misbehave as radio links do:
//! stall, garble, answer late, lose or add a byte, flood.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::os::fd::{FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use swarmrig::link::protocol::firmware::Firmware;
use swarmrig::link::Protocol;

/// How the simulated robot behaves, beyond the firmware's own answers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// Answers as the firmware does, at once.
    Normal,
    /// Reads but never answers.
    Stall,
    /// Answers with garbage.
    Garble,
    /// The next answer leaves this late; the later ones queue behind it (a
    /// serial firmware answers in order), as a radio link that retransmits.
    DelayNext(Duration),
    /// A stray byte before the next answer.
    StrayByte,
    /// The next answer loses its last byte.
    CutNext,
    /// An endless line of garbage, as fast as the line takes it, and no answer.
    Flood,
}

/// A simulated e-puck on the master side of a pty whose slave is reached
/// through a symlink (so a "dropped" robot can come back at the same path).
/// Its answers are the published firmware's (`swarmrig::link::protocol::firmware`,
/// modelled on GCtronic's `Asercom2.c` and York's `Asercom.c`).
pub struct SimRobot {
    mode: Arc<Mutex<Mode>>,
    received: Arc<Mutex<Vec<u8>>>,
    /// When each chunk of commands arrived.
    arrivals: Arc<Mutex<Vec<Instant>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}
fn openpty() -> (std::fs::File, PathBuf) {
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty fills two fds; we own them from here on.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0, "openpty");
    let path = std::fs::read_link(format!("/proc/self/fd/{slave}")).unwrap();
    // SAFETY: fds from openpty, owned once.
    let (master, slave) = unsafe { (std::fs::File::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
    // Raw mode on the slave, so the line discipline passes bytes through.
    // SAFETY: termios calls on a valid fd.
    unsafe {
        use std::os::fd::AsRawFd;
        let mut t: libc::termios = std::mem::zeroed();
        libc::tcgetattr(slave.as_raw_fd(), &mut t);
        libc::cfmakeraw(&mut t);
        libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &t);
        let flags = libc::fcntl(master.as_raw_fd(), libc::F_GETFL);
        libc::fcntl(master.as_raw_fd(), libc::F_SETFL, flags | libc::O_NONBLOCK);
        // Not inherited by the server processes a test starts: the robot
        // hangs up when this process drops the master.
        libc::fcntl(master.as_raw_fd(), libc::F_SETFD, libc::FD_CLOEXEC);
        libc::fcntl(slave.as_raw_fd(), libc::F_SETFD, libc::FD_CLOEXEC);
    }
    // Keep the slave open until the link opens it, so the master never sees EIO first.
    std::mem::forget(slave);
    (master, path)
}

impl SimRobot {
    pub fn start(link_path: &Path, protocol: Protocol) -> Self {
        Self::start_with(link_path, Firmware::new(protocol), Duration::ZERO)
    }

    /// A robot running `fw` whose first answer leaves `first_delay` late (a
    /// tty bound with `rfcomm bind` pages the robot on the first write).
    pub fn start_with(link_path: &Path, mut fw: Firmware, first_delay: Duration) -> Self {
        let (mut master, slave) = openpty();
        let _ = std::fs::remove_file(link_path);
        std::os::unix::fs::symlink(&slave, link_path).unwrap();
        let mode = Arc::new(Mutex::new(Mode::Normal));
        let received = Arc::new(Mutex::new(Vec::new()));
        let arrivals = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (m, r, a, s) = (mode.clone(), received.clone(), arrivals.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut buf = [0u8; 256];
            // Answers waiting to leave, in order, each with its time.
            let mut outbox: VecDeque<(Instant, Vec<u8>)> = VecDeque::new();
            let mut first = true;
            while !s.load(Ordering::Relaxed) {
                let mode = *m.lock().unwrap();
                if mode == Mode::Flood {
                    let _ = master.write_all(&[b'#'; 64]);
                }
                match master.read(&mut buf) {
                    Ok(n) if n > 0 => {
                        let now = Instant::now();
                        r.lock().unwrap().extend_from_slice(&buf[..n]);
                        a.lock().unwrap().push(now);
                        let mut answer = fw.feed(&buf[..n]);
                        if answer.is_empty() {
                            continue;
                        }
                        let mut at = now.max(outbox.back().map_or(now, |b| b.0));
                        if first {
                            at = now + first_delay;
                            first = false;
                        }
                        match mode {
                            Mode::Normal => {}
                            Mode::Stall | Mode::Flood => continue,
                            Mode::Garble => answer = b"#?!\x07garbled\r\n".to_vec(),
                            Mode::DelayNext(d) => {
                                at = now + d;
                                *m.lock().unwrap() = Mode::Normal;
                            }
                            Mode::StrayByte => {
                                answer.insert(0, 0x55);
                                *m.lock().unwrap() = Mode::Normal;
                            }
                            Mode::CutNext => {
                                answer.pop();
                                *m.lock().unwrap() = Mode::Normal;
                            }
                        }
                        outbox.push_back((at, answer));
                    }
                    _ => std::thread::sleep(Duration::from_millis(1)),
                }
                while outbox.front().is_some_and(|(at, _)| *at <= Instant::now()) {
                    let (_, bytes) = outbox.pop_front().unwrap();
                    let _ = master.write_all(&bytes);
                }
            }
            // Dropping the master hangs the line up.
        });
        Self {
            mode,
            received,
            arrivals,
            stop,
            thread: Some(thread),
        }
    }

    pub fn set(&self, mode: Mode) {
        *self.mode.lock().unwrap() = mode;
    }

    pub fn received(&self) -> Vec<u8> {
        self.received.lock().unwrap().clone()
    }

    pub fn take(&self) -> Vec<u8> {
        std::mem::take(&mut *self.received.lock().unwrap())
    }

    /// The longest gap between two arrivals of commands.
    pub fn longest_gap(&self) -> Duration {
        let a = self.arrivals.lock().unwrap();
        a.windows(2).map(|w| w[1] - w[0]).max().unwrap_or_default()
    }

    /// When each chunk of commands arrived, with the bytes so far at that moment.
    pub fn arrivals(&self) -> Vec<Instant> {
        self.arrivals.lock().unwrap().clone()
    }

    /// Hang up: the link sees the line drop.
    pub fn hang_up(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().unwrap().join().unwrap();
    }
}

/// `configs/demo.toml` with its first robots on serial links to `ttys` (in
/// robot order, each with its protocol), the others on dry-run; written to
/// `dir/lab.toml`.
pub fn demo_config_on(dir: &Path, ttys: &[(&Path, Protocol)]) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut config = std::fs::read_to_string(root.join("configs/demo.toml"))
        .unwrap()
        .replace("force = \"dry-run\"", "")
        .replace(
            "../fixtures/default",
            &root.join("fixtures/default").display().to_string(),
        );
    let mut from = 0;
    for (tty, protocol) in ttys {
        let at = from + config[from..].find("model = \"epuck1\"\n").expect("a robot") + "model = \"epuck1\"\n".len();
        let protocol = match protocol {
            Protocol::Epuck1Ascii => "epuck1-ascii",
            Protocol::Epuck1Binary => "epuck1-binary",
            Protocol::Epuck2 => "epuck2",
            Protocol::NusLine => "nus-line",
        };
        let link = format!(
            "[robots.link]\nkind = \"serial\"\npath = \"{}\"\nprotocol = \"{protocol}\"\n",
            tty.display()
        );
        config.insert_str(at, &link);
        from = at + link.len();
    }
    let cfg = dir.join("lab.toml");
    std::fs::write(&cfg, config).unwrap();
    cfg
}

/// The bytes of a protocol's stop command, and of its battery query (which
/// may follow a command).
pub fn stop_and_battery(protocol: Protocol) -> (Vec<u8>, Vec<u8>) {
    use swarmrig::link::protocol::{codec, Wire};
    let c = codec(protocol);
    (c.encode(&Wire::Stop), c.encode(&Wire::Battery))
}

/// Whether the last command in `bytes` (a battery query after it aside) is `protocol`'s stop.
pub fn ends_stopped(bytes: &[u8], protocol: Protocol) -> bool {
    let (stop, battery) = stop_and_battery(protocol);
    let mut b = bytes;
    while b.ends_with(&battery) {
        b = &b[..b.len() - battery.len()];
    }
    b.ends_with(&stop)
}
