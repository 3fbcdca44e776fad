//! The lab's credentials for camera nodes and a remote external controller: one directory holding a
//! certificate authority, a certificate and key for the server, and one for
//! each camera node (`swarmrig keys` makes them). zenoh's TLS transport
//! uses them for mutual authentication: the server accepts only peers whose
//! certificate the lab's CA signed, and its access control lets each node
//! publish only on its own camera's keys (the certificate's common name,
//! `camera-<name>`, is the node's identity).
//!
//! ```text
//! keys/
//!   ca.pem  ca.key                      the authority (keep ca.key off the lab network)
//!   server.pem  server.key              the server
//!   camera-<name>.pem  camera-<name>.key  each camera node
//!   controller.pem  controller.key      an external controller on another computer
//! ```
//!
//! Keys are ECDSA P-256, PKCS#8 PEM, written readable by their owner only;
//! a key file that others can read is refused when it is used.

use std::io::Write;
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
    PKCS_ECDSA_P256_SHA256,
};

/// The authority's certificate, in the keys directory.
pub const CA_CERT: &str = "ca.pem";
/// The authority's private key.
pub const CA_KEY: &str = "ca.key";

/// Credential errors.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A credential file is missing or unsafe.
    #[error("{0}")]
    Unsafe(String),
    /// A certificate could not be made or read.
    #[error("certificate {what}: {message}")]
    Certificate {
        /// Which.
        what: String,
        /// rcgen's message.
        message: String,
    },
}

/// Whose credentials: the server or a camera node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Identity {
    /// The server.
    Server,
    /// The camera node of this camera.
    Camera(String),
    /// An external controller on another computer (`[controller.external]`).
    Controller,
}

impl Identity {
    /// The certificate's common name, which the server's access control matches.
    pub fn common_name(&self) -> String {
        match self {
            Identity::Server => "server".into(),
            Identity::Camera(name) => format!("camera-{name}"),
            Identity::Controller => "controller".into(),
        }
    }
}

/// One identity's files in a keys directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Credentials {
    /// The lab's CA certificate.
    pub ca: PathBuf,
    /// This identity's certificate.
    pub cert: PathBuf,
    /// This identity's private key.
    pub key: PathBuf,
}

impl Credentials {
    /// The files of `who` in `dir`.
    pub fn of(dir: &Path, who: &Identity) -> Self {
        let cn = who.common_name();
        Self {
            ca: dir.join(CA_CERT),
            cert: dir.join(format!("{cn}.pem")),
            key: dir.join(format!("{cn}.key")),
        }
    }

    /// Check that the three files exist, that the key is private, and that
    /// no one else can change the authority, the certificate or their
    /// directory (whoever can replace `ca.pem` decides whom the lab trusts).
    pub fn check(&self) -> Result<(), KeyError> {
        use std::os::unix::fs::PermissionsExt;
        for f in [&self.ca, &self.cert] {
            if !f.is_file() {
                return Err(KeyError::Unsafe(format!(
                    "{} is missing: `swarmrig keys` makes it",
                    f.display()
                )));
            }
        }
        let dir = self.ca.parent().unwrap_or(Path::new("."));
        for f in [&self.ca, &self.cert, &dir.to_path_buf()] {
            let mode = std::fs::metadata(f)
                .map_err(|source| KeyError::Io {
                    path: f.to_path_buf(),
                    source,
                })?
                .permissions()
                .mode();
            if mode & 0o022 != 0 {
                return Err(KeyError::Unsafe(format!(
                    "{} can be changed by others (mode {:03o}): chmod go-w {}",
                    f.display(),
                    mode & 0o777,
                    f.display()
                )));
            }
        }
        crate::checks::read_private(&self.key).map_err(KeyError::Unsafe)?;
        Ok(())
    }
}

/// What [`ensure`] did with each file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Issued {
    /// Files written now.
    pub written: Vec<PathBuf>,
    /// Files that were there and were kept.
    pub kept: Vec<PathBuf>,
}

/// Make sure `dir` holds an authority and credentials for every one of
/// `who`: what exists is kept (an existing authority signs the new
/// certificates), what is missing is made. The server's certificate names
/// `hosts` (the names and addresses nodes reach it by) as its subject
/// alternative names, as TLS name verification requires; one that lacks
/// any of them is issued again. Signing needs `ca.key`: when it is kept
/// elsewhere and something must be signed, the error says so.
pub fn ensure(dir: &Path, who: &[Identity], hosts: &[String]) -> Result<Issued, KeyError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| KeyError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut issued = Issued::default();
    // What must be signed: identities with neither file, and a server
    // certificate that does not name every host. One file of a pair alone
    // is a mistake to resolve by hand, not to paper over.
    let mut to_sign = Vec::new();
    for id in who {
        let files = Credentials::of(dir, id);
        match (files.cert.is_file(), files.key.is_file()) {
            (false, false) => to_sign.push(id.clone()),
            (true, true) if *id == Identity::Server && !names_all(&files.cert, hosts)? => to_sign.push(id.clone()),
            (true, true) => issued.kept.extend([files.cert, files.key]),
            (true, false) | (false, true) => {
                let (have, missing) = match files.cert.is_file() {
                    true => (&files.cert, &files.key),
                    false => (&files.key, &files.cert),
                };
                return Err(KeyError::Unsafe(format!(
                    "{} is there but {} is not: restore it, or remove {} to have both made anew",
                    have.display(),
                    missing.display(),
                    have.display()
                )));
            }
        }
    }
    let (ca_cert, ca_key) = (dir.join(CA_CERT), dir.join(CA_KEY));
    let issuer = match (ca_cert.is_file(), ca_key.is_file()) {
        _ if to_sign.is_empty() => {
            if ca_cert.is_file() {
                issued.kept.push(ca_cert.clone());
            }
            return Ok(issued);
        }
        (true, true) => {
            let key_pem = crate::checks::read_private(&ca_key).map_err(KeyError::Unsafe)?;
            let cert_pem = std::fs::read_to_string(&ca_cert).map_err(io(&ca_cert))?;
            let key = KeyPair::from_pem(&key_pem).map_err(cert_err("authority key"))?;
            issued.kept.extend([ca_cert.clone(), ca_key.clone()]);
            Issuer::from_ca_cert_pem(&cert_pem, key).map_err(cert_err("authority"))?
        }
        (true, false) => {
            return Err(KeyError::Unsafe(format!(
                "{} is not here: signing {} needs the authority's key; put it back from where it is kept \
                 (and remove it again afterwards)",
                ca_key.display(),
                to_sign.iter().map(Identity::common_name).collect::<Vec<_>>().join(", ")
            )))
        }
        (false, true) => {
            return Err(KeyError::Unsafe(format!(
                "{} is here without {}: restore the authority's certificate",
                ca_key.display(),
                ca_cert.display()
            )))
        }
        (false, false) => {
            let mut params = CertificateParams::new(Vec::<String>::new()).map_err(cert_err("authority"))?;
            params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
            params
                .distinguished_name
                .push(DnType::CommonName, "swarmrig lab authority");
            params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
            let key = KeyPair::generate_for(&PKCS_ECDSA_P256_SHA256).map_err(cert_err("authority key"))?;
            let cert = params.self_signed(&key).map_err(cert_err("authority"))?;
            write(&ca_cert, &cert.pem(), false)?;
            write(&ca_key, &key.serialize_pem(), true)?;
            issued.written.extend([ca_cert.clone(), ca_key.clone()]);
            Issuer::new(params, key)
        }
    };
    for id in &to_sign {
        let files = Credentials::of(dir, id);
        let names = match id {
            Identity::Server => hosts.to_vec(),
            Identity::Camera(_) | Identity::Controller => Vec::new(),
        };
        let what = id.common_name();
        let mut params = CertificateParams::new(names).map_err(cert_err(&what))?;
        params.distinguished_name.push(DnType::CommonName, what.clone());
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        params.use_authority_key_identifier_extension = true;
        let key = KeyPair::generate_for(&PKCS_ECDSA_P256_SHA256).map_err(cert_err(&what))?;
        let cert = params.signed_by(&key, &issuer).map_err(cert_err(&what))?;
        // A server certificate issued again replaces the old pair.
        for f in [&files.cert, &files.key] {
            if f.is_file() {
                std::fs::remove_file(f).map_err(io(f))?;
            }
        }
        write(&files.cert, &cert.pem(), false)?;
        write(&files.key, &key.serialize_pem(), true)?;
        issued.written.extend([files.cert, files.key]);
    }
    Ok(issued)
}

/// The subject alternative names of the certificate at `path`: DNS names
/// and IP addresses, as text.
fn names_of(path: &Path) -> Result<Vec<String>, KeyError> {
    let bad = |message: String| KeyError::Certificate {
        what: path.display().to_string(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|source| KeyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let (_, pem) = x509_parser::pem::parse_x509_pem(&bytes).map_err(|e| bad(e.to_string()))?;
    let cert = pem.parse_x509().map_err(|e| bad(e.to_string()))?;
    let san = cert.subject_alternative_name().map_err(|e| bad(e.to_string()))?;
    let names = san.map(|s| s.value.general_names.clone()).unwrap_or_default();
    Ok(names
        .iter()
        .filter_map(|n| match n {
            x509_parser::extensions::GeneralName::DNSName(d) => Some(d.to_string()),
            x509_parser::extensions::GeneralName::IPAddress(b) => match b.len() {
                4 => <[u8; 4]>::try_from(*b)
                    .ok()
                    .map(|a| std::net::IpAddr::from(a).to_string()),
                16 => <[u8; 16]>::try_from(*b)
                    .ok()
                    .map(|a| std::net::IpAddr::from(a).to_string()),
                _ => None,
            },
            _ => None,
        })
        .collect())
}

/// Whether the certificate at `path` names every one of `hosts`.
fn names_all(path: &Path, hosts: &[String]) -> Result<bool, KeyError> {
    let names = names_of(path)?;
    Ok(hosts.iter().all(|h| {
        let ip = h.parse::<std::net::IpAddr>().ok();
        names.iter().any(|n| match ip {
            Some(ip) => n.parse::<std::net::IpAddr>().is_ok_and(|m| m == ip),
            None => n.eq_ignore_ascii_case(h),
        })
    }))
}

/// The names the server's certificate in `dir` holds, for people.
pub fn server_names(dir: &Path) -> Result<Vec<String>, KeyError> {
    names_of(&Credentials::of(dir, &Identity::Server).cert)
}

fn cert_err(what: &str) -> impl FnOnce(rcgen::Error) -> KeyError + '_ {
    move |e| KeyError::Certificate {
        what: what.to_string(),
        message: e.to_string(),
    }
}

/// Write a new file; a private one is created readable by its owner only.
fn write(path: &Path, text: &str, private: bool) -> Result<(), KeyError> {
    use std::os::unix::fs::OpenOptionsExt;
    let io = |source| KeyError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(if private { 0o600 } else { 0o644 })
        .open(path)
        .map_err(io)?;
    f.write_all(text.as_bytes()).map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn makes_an_authority_and_signs_every_identity_keeping_what_exists() {
        let dir = tempfile::tempdir().unwrap();
        let who = [Identity::Server, Identity::Camera("left".into())];
        let first = ensure(dir.path(), &who, &["127.0.0.1".into(), "localhost".into()]).unwrap();
        assert_eq!(first.written.len(), 6);
        for id in &who {
            Credentials::of(dir.path(), id).check().unwrap();
        }
        // Another camera later: the same authority signs it; nothing is rewritten.
        let ca_before = std::fs::read_to_string(dir.path().join(CA_CERT)).unwrap();
        let more = [
            Identity::Server,
            Identity::Camera("left".into()),
            Identity::Camera("right".into()),
        ];
        let second = ensure(dir.path(), &more, &["127.0.0.1".into()]).unwrap();
        assert_eq!(second.written.len(), 2);
        assert_eq!(std::fs::read_to_string(dir.path().join(CA_CERT)).unwrap(), ca_before);
        // A new name for the server: its certificate is issued again.
        let third = ensure(dir.path(), &more, &["127.0.0.1".into(), "lab-pc".into()]).unwrap();
        assert_eq!(third.written.len(), 2);
        let names = server_names(dir.path()).unwrap();
        assert!(
            names.contains(&"lab-pc".to_string()) && names.contains(&"127.0.0.1".to_string()),
            "{names:?}"
        );
    }

    #[test]
    fn the_authority_key_kept_elsewhere_is_asked_for_only_when_needed() {
        let dir = tempfile::tempdir().unwrap();
        let who = [Identity::Server, Identity::Camera("left".into())];
        ensure(dir.path(), &who, &["127.0.0.1".into()]).unwrap();
        std::fs::rename(dir.path().join(CA_KEY), dir.path().join("elsewhere.key")).unwrap();
        // Nothing to sign: fine without it.
        assert!(ensure(dir.path(), &who, &["127.0.0.1".into()])
            .unwrap()
            .written
            .is_empty());
        // A new camera: the error says where the key is needed.
        let more = [Identity::Server, Identity::Camera("right".into())];
        let e = ensure(dir.path(), &more, &["127.0.0.1".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("ca.key is not here") && e.contains("camera-right"), "{e}");
        // Half a pair: named, not overwritten.
        std::fs::remove_file(dir.path().join("camera-left.key")).unwrap();
        let e = ensure(dir.path(), &who, &[]).unwrap_err().to_string();
        assert!(e.contains("camera-left.pem is there but"), "{e}");
    }

    #[test]
    fn a_key_others_can_read_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let who = [Identity::Camera("left".into())];
        ensure(dir.path(), &who, &[]).unwrap();
        let files = Credentials::of(dir.path(), &who[0]);
        std::fs::set_permissions(&files.key, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = files.check().unwrap_err().to_string();
        assert!(e.contains("readable by others"), "{e}");
        assert_eq!(Identity::Camera("left".into()).common_name(), "camera-left");
    }
}
