"""Who may log in to a secure graph's bus (`bus.secure`, see rowpilot.acl for what each may do).

The users file (`user:password` lines, the Zenoh usrpwd dictionary, mode 0600) and the live view's
token (`write_users`, `write_token`: what `rowpilot secrets` makes), the Zenoh entries that log one
process in (`session_entries`: rowpilot.bus.zenoh_config applies them; the hub checks the dictionary),
and a CA with leaf certificates for TLS links (`make_certificates`, with the optional `cryptography`
package: the tests and `rowpilot secrets --certs` use it).
"""
from __future__ import annotations

import datetime
import ipaddress
import os
import secrets
from pathlib import Path
from typing import Any, Iterable

from rowpilot.errors import ConfigError, MissingExtraError

LAUNCH_USER = "launch"
TOOLS_USER = "tools"
OPERATOR_USER = "operator"  # `rowpilot stop | pause | resume` log in as this user (issue 19)
DEFAULT_VIEWERS = ("tools", "base")
DEFAULT_OPERATORS = (OPERATOR_USER,)


# ---------------------------------------------------------------------------------------------
# the users file
# ---------------------------------------------------------------------------------------------


def read_users(path: str | os.PathLike) -> dict[str, str]:
    """`user:password` lines -> {user: password}. ConfigError when unreadable or malformed."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise ConfigError(str(path), None, "bus.secure.users",
                          f"cannot read the credentials file: {e.strerror} (make one with "
                          f"`rowpilot secrets graph.yaml --profile secure`)") from None
    users = {}
    for i, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        user, sep, pw = line.partition(":")
        if not sep or not user or not pw:
            raise ConfigError(str(path), i, "bus.secure.users", "expected user:password")
        users[user] = pw
    return users


def write_users(path: str | os.PathLike, users: Iterable[str], existing: dict[str, str] | None = None) -> dict[str, str]:
    """Write a dictionary with a random 24-byte password per user (kept where `existing` has one), mode 0600."""
    out = dict(existing or {})
    for u in users:
        out.setdefault(u, secrets.token_urlsafe(24))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write("".join(f"{u}:{p}\n" for u, p in out.items()))
    return out


LIVE_TOKEN_FILE = "live-token.txt"  # beside the users file: the live view's login (drivers/live/gate.py)


def write_token(path: str | os.PathLike) -> tuple[str, bool]:
    """A random 32-byte URL-safe token in `path` (mode 0600), kept if the file is there; (token, kept)."""
    path = Path(path)
    if path.exists():
        return path.read_text().strip(), True
    token = secrets.token_urlsafe(32)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    return token, False


def graph_users(graph, viewers: Iterable[str] | None = None) -> list[str]:
    """Every user a graph's processes log in as: the launcher, each node, the viewers."""
    v = list(viewers if viewers is not None else graph.bus.secure.get("viewers", DEFAULT_VIEWERS))
    ops = [u for u in graph.bus.secure.get("operators", DEFAULT_OPERATORS) if u not in v]
    up = [graph.bus.secure["uplink_user"]] if graph.bus.secure.get("uplink_user") else []
    return [LAUNCH_USER, *up, *[d.name for d in graph.nodes], *[u for u in [*v, *ops] if u != LAUNCH_USER]]


# ---------------------------------------------------------------------------------------------
# the Zenoh configuration of one process
# ---------------------------------------------------------------------------------------------


def session_entries(bus, user: str | None, hub: bool) -> dict[str, Any]:
    """Zenoh config entries ("path": value) that secure one process of a graph.

    hub: the launcher (router, checks the dictionary, listens on bus.hub); else a client of the hub."""
    sec = bus.secure
    users_file = sec.get("users")
    if not users_file:
        raise ConfigError("graph", None, "bus.secure.users", "a secure bus needs a credentials file (user:password lines)")
    # the hub logs in to a swarm router as the rover (`uplink_user`, e.g. rover-1), else as `launch`
    user = user or ((sec.get("uplink_user") or LAUNCH_USER) if hub else sec.get("user") or TOOLS_USER)
    out: dict[str, Any] = login_entries(users_file, user, checks_others=hub, field="bus.secure.users")
    if hub:
        out["mode"] = "router"
        out["listen/endpoints"] = [bus.hub]
        out["connect/endpoints"] = list(bus.connect)
        # a rover's graph is one router: it must not try to route through others as a peer would
        out["scouting/gossip/enabled"] = False
    else:
        out["mode"] = "client"
        out["listen/endpoints"] = []
        out["connect/endpoints"] = [bus.hub]
        out["scouting/gossip/enabled"] = False
    tls = sec.get("tls") or {}
    if tls:
        out.update(tls_entries(tls, listen=hub))
    return out


def login_entries(users_file, user: str, checks_others: bool, field: str) -> dict[str, Any]:
    """The Zenoh usrpwd entry for logging in as `user` with its password from users_file; a router
    that checks who connects to it (checks_others) also gets the dictionary. field names the setting
    in an error (a missing user)."""
    users = read_users(users_file)
    if user not in users:
        raise ConfigError(str(users_file), None, field, f"no password for user {user!r}")
    auth = {"user": user, "password": users[user]}
    if checks_others:
        auth["dictionary_file"] = str(users_file)
    return {"transport/auth/usrpwd": auth}


def tls_entries(tls: dict, listen: bool) -> dict[str, Any]:
    """Zenoh TLS entries from {ca, cert, key, mtls}: the CA verifies the other end; cert/key are ours."""
    out: dict[str, Any] = {}
    if tls.get("ca"):
        out["transport/link/tls/root_ca_certificate"] = str(tls["ca"])
    if tls.get("cert") and tls.get("key"):
        out["transport/link/tls/listen_certificate"] = str(tls["cert"])
        out["transport/link/tls/listen_private_key"] = str(tls["key"])
        out["transport/link/tls/connect_certificate"] = str(tls["cert"])
        out["transport/link/tls/connect_private_key"] = str(tls["key"])
    if tls.get("mtls"):
        out["transport/link/tls/enable_mtls"] = True
    out["transport/link/tls/verify_name_on_connect"] = bool(tls.get("verify_name", True))
    return out


# ---------------------------------------------------------------------------------------------
# certificates
# ---------------------------------------------------------------------------------------------


def require_cryptography() -> None:
    """Certificates need `cryptography`, an optional package (the `secure` extra): a clear error if absent."""
    import importlib.util

    if importlib.util.find_spec("cryptography") is None:
        raise MissingExtraError("making certificates (--certs)", "cryptography", "secure")


def make_certificates(folder: str | os.PathLike, names: dict[str, list[str]], days: int = 825) -> dict[str, dict]:
    """A CA and one leaf certificate per name, each valid for the given hosts (IPs or DNS names).

    Returns {"ca": {"cert": path}, name: {"cert": path, "key": path}, ...}; keys are mode 0600.
    The CN of each leaf is its name (Zenoh's ACL can match it with cert_common_names)."""
    require_cryptography()
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.timezone.utc) - datetime.timedelta(minutes=5)

    def write_key(path: Path, key) -> None:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                      serialization.NoEncryption()))

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "rowpilot farm CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(now)
          .not_valid_after(now + datetime.timedelta(days=days))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                                       key_encipherment=False, data_encipherment=False, key_agreement=False,
                                       encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    (folder / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    write_key(folder / "ca.key", ca_key)
    out: dict[str, dict] = {"ca": {"cert": str(folder / "ca.pem"), "key": str(folder / "ca.key")}}
    for name, hosts in names.items():
        key = ec.generate_private_key(ec.SECP256R1())
        sans = []
        for h in hosts:
            try:
                sans.append(x509.IPAddress(ipaddress.ip_address(h)))
            except ValueError:
                sans.append(x509.DNSName(h))
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
                .issuer_name(ca_name).public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now).not_valid_after(now + datetime.timedelta(days=days))
                .add_extension(x509.SubjectAlternativeName(sans or [x509.DNSName(name)]), critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        (folder / f"{name}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        write_key(folder / f"{name}.key", key)
        out[name] = {"cert": str(folder / f"{name}.pem"), "key": str(folder / f"{name}.key")}
    return out


def resolve_paths(secure: dict, base: Path) -> dict:
    """bus.secure with its file paths (users, tls.ca/cert/key) made absolute against `base`."""
    out = dict(secure)

    def fix(p):
        p = Path(os.path.expanduser(str(p)))
        return str(p if p.is_absolute() else base / p)

    if out.get("users"):
        out["users"] = fix(out["users"])
    if isinstance(out.get("tls"), dict):
        out["tls"] = {k: (fix(v) if k in ("ca", "cert", "key") and v else v) for k, v in out["tls"].items()}
    return out
