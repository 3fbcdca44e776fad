//! `swarmrig keys --config FILE`: make the lab's certificate authority and
//! the certificates and keys of the server, of every remote camera's node
//! and, when `[controller.external]` listens on TLS, of the external
//! controller, in `network.keys` ([`crate::keys`]). What exists is kept, so the
//! command also adds a camera to a lab that has its authority already.

use std::path::PathBuf;

use anyhow::Result;

use super::BadInput;
use crate::config::{self, Overrides};
use crate::keys::{ensure, Identity, CA_CERT, CA_KEY};

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The lab config: `network.keys` is where the files go, its remote
    /// `[[cameras]]` get one certificate each.
    #[arg(long)]
    pub config: PathBuf,
    /// Another name or address camera nodes reach the server by (the
    /// endpoint's host, `localhost` and `127.0.0.1` are always in).
    #[arg(long = "host", value_name = "NAME")]
    pub hosts: Vec<String>,
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let s = config::load(&args.config, &Overrides::default())?;
    let Some(dir) = s.network.keys.clone() else {
        return Err(BadInput(format!(
            "{}: set network.keys = \"DIR\" (where the lab's keys go, relative to the file) first",
            s.path.display()
        ))
        .into());
    };
    let mut who = vec![Identity::Server];
    who.extend(
        s.cameras
            .iter()
            .filter(|c| c.remote)
            .map(|c| Identity::Camera(c.name.clone())),
    );
    let controller_endpoint = match s.controller.external_section.as_ref().map(|e| &e.endpoint) {
        Some(crate::control::external::Endpoint::Tls(e)) => Some(e.as_str()),
        _ => None,
    };
    if controller_endpoint.is_some() {
        who.push(Identity::Controller);
    }
    // The server is reached by its endpoints' hosts (a wildcard address names no host).
    let host = |endpoint: &str| {
        endpoint
            .split_once('/')
            .and_then(|(_, hp)| hp.rsplit_once(':'))
            .map(|(h, _)| h.trim_start_matches('[').trim_end_matches(']').to_string())
            .filter(|h| h.parse::<std::net::IpAddr>().map_or(true, |ip| !ip.is_unspecified()))
    };
    let mut hosts: Vec<String> = [Some(s.network.endpoint.as_str()), controller_endpoint]
        .into_iter()
        .flatten()
        .filter_map(host)
        .collect();
    hosts.extend(["localhost".to_string(), "127.0.0.1".to_string()]);
    hosts.extend(args.hosts);
    hosts.sort();
    hosts.dedup();
    let issued = ensure(&dir, &who, &hosts)?;
    for f in &issued.written {
        println!("wrote {}", f.display());
    }
    for f in &issued.kept {
        println!("kept  {}", f.display());
    }
    println!(
        "the server's certificate names {}",
        crate::keys::server_names(&dir)?.join(", ")
    );
    println!(
        "copy {} and a node's camera-<name>.pem and camera-<name>.key (an external controller's controller.pem and controller.key) to its computer's {}; keep {} off the lab network",
        dir.join(CA_CERT).display(),
        dir.display(),
        dir.join(CA_KEY).display()
    );
    Ok(())
}
