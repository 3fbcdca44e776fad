//! Where the server listens for an external controller, and the zenoh
//! configuration of that listener.
//!
//! - `local`: a Unix socket `<lab>.sock` in a directory only this user may
//!   enter (`$XDG_RUNTIME_DIR/swarmrig/`, else `/tmp/swarmrig-<uid>/`, mode
//!   0700). The kernel's permissions are the authentication: another user
//!   cannot connect. A directory made by someone else, or open to others,
//!   is refused rather than used.
//! - `tls/HOST:PORT`: zenoh over mutual TLS with the lab's keys; the client
//!   presents `controller.pem` (common name `controller`), and the access
//!   control lets it do nothing but read the worlds and answer them.
//!
//! The Python client (`python/swarmrig/_endpoint.py`) finds the same path by
//! the same rule.

use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use super::BridgeError;
use crate::control::external::Endpoint;
use crate::keys::{Credentials, Identity};

/// The directory of this user's local sockets.
pub fn socket_dir() -> PathBuf {
    match std::env::var_os("XDG_RUNTIME_DIR").filter(|d| !d.is_empty()) {
        Some(d) => PathBuf::from(d).join("swarmrig"),
        None => PathBuf::from(format!("/tmp/swarmrig-{}", nix::unistd::getuid())),
    }
}

/// The local socket of lab `lab`.
pub fn socket_path(lab: &str) -> PathBuf {
    socket_dir().join(format!("{lab}.sock"))
}

/// Make (or check) the socket directory: ours, and closed to everyone else.
fn private_dir(dir: &Path) -> Result<(), BridgeError> {
    let unsafe_dir = |why: String| BridgeError::Unsafe(format!("{}: {why}", dir.display()));
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(unsafe_dir(format!("cannot create it: {e}"))),
    }
    let meta = std::fs::symlink_metadata(dir).map_err(|e| unsafe_dir(e.to_string()))?;
    if !meta.is_dir() {
        return Err(unsafe_dir("not a directory".into()));
    }
    if meta.uid() != nix::unistd::getuid().as_raw() {
        return Err(unsafe_dir(format!(
            "owned by uid {}, not by this user: another user could listen in its place",
            meta.uid()
        )));
    }
    if meta.permissions().mode() & 0o077 != 0 {
        return Err(unsafe_dir(format!(
            "mode {:o} lets others in (chmod 700 it)",
            meta.permissions().mode() & 0o777
        )));
    }
    Ok(())
}

/// Clear a socket left by a session that ended without removing it; refuse
/// when a session of the same lab is listening on it.
fn clear_stale(path: &Path, lab: &str) -> Result<(), BridgeError> {
    if std::fs::symlink_metadata(path).is_err() {
        return Ok(());
    }
    match std::os::unix::net::UnixStream::connect(path) {
        // Nobody listens: a dead session's socket.
        Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => std::fs::remove_file(path)
            .map_err(|e| BridgeError::Unsafe(format!("{}: cannot remove: {e}", path.display()))),
        // Someone answers, or might (a full backlog): never take it over.
        _ => Err(BridgeError::Busy {
            lab: lab.to_string(),
            path: path.to_path_buf(),
        }),
    }
}

/// The longest path a Unix socket address holds (`sun_path`, less its NUL).
const MAX_SOCKET_PATH: usize = 107;

/// The server's zenoh configuration for `endpoint`, and the socket file to
/// remove at the end (local only).
pub fn server_config(
    endpoint: &Endpoint,
    lab: &str,
    keys: Option<&Path>,
) -> Result<(zenoh::Config, Option<PathBuf>), BridgeError> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, key: &str, value: &str| {
        c.insert_json5(key, value).map_err(|e| BridgeError::Zenoh {
            what: "config",
            message: e.to_string(),
        })
    };
    let json = |v: &str| serde_json::to_string(v).unwrap_or_default();
    set(&mut c, "mode", "\"peer\"")?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    // No peer learns other addresses from the server, nor it from them.
    set(&mut c, "scouting/gossip/enabled", "false")?;
    set(&mut c, "connect/endpoints", "[]")?;
    set(
        &mut c,
        "transport/link/rx/max_message_size",
        &crate::nodes::ZENOH_MAX_MESSAGE.to_string(),
    )?;
    match endpoint {
        Endpoint::Local => {
            let path = socket_path(lab);
            let len = path.as_os_str().len();
            if len > MAX_SOCKET_PATH {
                return Err(BridgeError::Unsafe(format!(
                    "{}: {len} bytes, longer than a socket address holds ({MAX_SOCKET_PATH}): set XDG_RUNTIME_DIR to a shorter directory or shorten lab.name",
                    path.display()
                )));
            }
            private_dir(path.parent().unwrap_or(Path::new("/")))?;
            clear_stale(&path, lab)?;
            let listen = format!("unixsock-stream/{}", path.display());
            set(&mut c, "listen/endpoints", &format!("[{}]", json(&listen)))?;
            Ok((c, Some(path)))
        }
        Endpoint::Tls(e) => {
            let dir = keys.ok_or_else(|| BridgeError::Unsafe("network.keys is not set".into()))?;
            let files = Credentials::of(dir, &Identity::Server);
            files.check().map_err(|e| BridgeError::Unsafe(e.to_string()))?;
            let ctl = Credentials::of(dir, &Identity::Controller);
            if !ctl.cert.is_file() {
                tracing::warn!(
                    cert = %ctl.cert.display(),
                    "no controller certificate yet: `swarmrig keys --config FILE` makes it"
                );
            }
            let text = |p: &Path| json(&p.to_string_lossy());
            set(&mut c, "listen/endpoints", &format!("[{}]", json(e)))?;
            set(&mut c, "transport/link/protocols", "[\"tls\"]")?;
            set(&mut c, "transport/link/tls/root_ca_certificate", &text(&files.ca))?;
            set(&mut c, "transport/link/tls/enable_mtls", "true")?;
            set(&mut c, "transport/link/tls/listen_certificate", &text(&files.cert))?;
            set(&mut c, "transport/link/tls/listen_private_key", &text(&files.key))?;
            set(&mut c, "access_control", &access_control(lab).to_string())?;
            Ok((c, None))
        }
    }
}

/// The key expressions of lab `lab`: `(worlds, answers)`.
pub fn keys(lab: &str) -> (String, String) {
    (
        format!("swarmrig/{lab}/controller/world"),
        format!("swarmrig/{lab}/controller/velocities"),
    )
}

/// The access control of a remote controller: everything denied, but for
/// the certificate `controller` reading the worlds and answering them.
pub fn access_control(lab: &str) -> serde_json::Value {
    let (world, answers) = keys(lab);
    serde_json::json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": [
            {"id": "answer", "messages": ["put"], "flows": ["ingress"], "permission": "allow", "key_exprs": [answers]},
            {"id": "answers-subscribed", "messages": ["declare_subscriber"], "flows": ["egress"], "permission": "allow", "key_exprs": [answers]},
            {"id": "read-worlds", "messages": ["declare_subscriber"], "flows": ["ingress"], "permission": "allow", "key_exprs": [world]},
            {"id": "worlds", "messages": ["put"], "flows": ["egress"], "permission": "allow", "key_exprs": [world]},
        ],
        "subjects": [
            {"id": "controller", "cert_common_names": [Identity::Controller.common_name()], "link_protocols": ["tls"]},
        ],
        "policies": [
            {"id": "controller", "rules": ["answer", "answers-subscribed", "read-worlds", "worlds"], "subjects": ["controller"]},
        ],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_directory_open_to_others_or_a_live_socket_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("s");
        private_dir(&dir).unwrap();
        assert_eq!(std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777, 0o700);
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        let e = private_dir(&dir).unwrap_err().to_string();
        assert!(e.contains("mode 755 lets others in"), "{e}");
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
        // A socket someone listens on is a running session; a dead one is cleared.
        let path = dir.join("lab.sock");
        let live = std::os::unix::net::UnixListener::bind(&path).unwrap();
        let e = clear_stale(&path, "lab").unwrap_err().to_string();
        assert!(e.contains("another session of lab `lab`"), "{e}");
        drop(live);
        clear_stale(&path, "lab").unwrap();
        assert!(!path.exists());
    }
}
