"""Where a lab's server listens for its external controller, and the zenoh
configuration that reaches it.

The rule is the server's (``src/bridge/endpoint.rs``): ``local`` is the Unix
socket ``<lab>.sock`` in ``$XDG_RUNTIME_DIR/swarmrig/`` (else
``/tmp/swarmrig-<uid>/``), a directory only its user may enter; ``tls/HOST:PORT``
is mutual TLS with the lab's keys (``controller.pem`` and ``controller.key``
in ``network.keys``, made by ``swarmrig keys``).
"""

from __future__ import annotations

import json
import os
import stat
import tomllib
from dataclasses import dataclass
from pathlib import Path

import zenoh


class ConfigError(Exception):
    """The lab file does not say how to reach its server, or says it unsafely."""


@dataclass(frozen=True)
class Endpoint:
    """How to reach one lab's server."""

    lab: str
    #: ``unixsock-stream/…`` or ``tls/HOST:PORT``.
    locator: str
    #: The keys directory (TLS only).
    keys: Path | None
    #: The private socket directory (local only), checked before every connection.
    private_dir: Path | None = None

    @property
    def world_key(self) -> str:
        return f"swarmrig/{self.lab}/controller/world"

    @property
    def answer_key(self) -> str:
        return f"swarmrig/{self.lab}/controller/velocities"


def socket_dir() -> Path:
    """This user's directory of local sockets (the server's rule)."""
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime:
        return Path(runtime) / "swarmrig"
    return Path(f"/tmp/swarmrig-{os.getuid()}")


def check_private(d: Path) -> bool:
    """Whether the socket directory is there and private to this user; a
    directory anyone else made, or can enter, is refused (raises)."""
    try:
        st = d.lstat()
    except FileNotFoundError:
        return False  # the server has not started yet
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
        raise ConfigError(
            f"{d}: not a private directory of this user (mode {st.st_mode & 0o777:o}, uid {st.st_uid}); "
            "refusing to talk to whatever listens there"
        )
    return True


def from_config(path: str | os.PathLike[str]) -> Endpoint:
    """Read the lab file the server runs: ``lab.name``,
    ``controller.external.endpoint`` and ``network.keys``."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text())
    except OSError as e:
        raise ConfigError(f"{p}: {e.strerror}") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: {e}") from e
    lab = doc.get("lab", {}).get("name", "lab")  # the server's default
    if not isinstance(lab, str) or not lab:
        raise ConfigError(f"{p}: lab.name must be a name")
    ext = doc.get("controller", {}).get("external", {})
    where = ext.get("endpoint", "local")
    if where == "local":
        d = socket_dir()
        return Endpoint(lab, f"unixsock-stream/{d / (lab + '.sock')}", None, d)
    if isinstance(where, str) and where.startswith("tls/"):
        keys = doc.get("network", {}).get("keys")
        if not isinstance(keys, str):
            raise ConfigError(f"{p}: controller.external.endpoint is TLS but network.keys is not set")
        return Endpoint(lab, where, (p.parent / keys).resolve())
    raise ConfigError(f"{p}: controller.external.endpoint: expected `local` or `tls/HOST:PORT`, got {where!r}")


def zenoh_config(e: Endpoint) -> zenoh.Config:
    """A client's configuration: connect to the server only, no scouting."""
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([e.locator]))
    c.insert_json5("scouting/multicast/enabled", "false")
    if e.keys is not None:
        for f in ("ca.pem", "controller.pem", "controller.key"):
            if not (e.keys / f).is_file():
                raise ConfigError(f"{e.keys / f}: missing (`swarmrig keys --config FILE` makes it)")
        c.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(e.keys / "ca.pem")))
        c.insert_json5("transport/link/tls/enable_mtls", "true")
        c.insert_json5("transport/link/tls/connect_certificate", json.dumps(str(e.keys / "controller.pem")))
        c.insert_json5("transport/link/tls/connect_private_key", json.dumps(str(e.keys / "controller.key")))
        c.insert_json5("transport/link/tls/verify_name_on_connect", "true")
    return c
