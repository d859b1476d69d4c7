"""Securing a server's Zenoh network with Zenoh's own TLS, user/password and access control.

``bcssn-sim secure-setup`` writes a complete, working set of Zenoh JSON5 configs: one for the server
(a router listening on ``tls/...``, every session authenticated by user/password, an ACL that denies
by default) and one per world, whose credentials may only publish, query and subscribe under its
own ``bcssn/v1/world/{id}/**`` and ask the servers' ``bcssn/v1/server/**`` keys (never answer on them,
so a world cannot pose as a server). Every process takes its file with ``--zenoh-config``.

The PKI it makes is a throwaway one (a CA and a server certificate valid for 127.0.0.1 and
localhost, two days): for tests and trials. A deployment brings its own certificates
(``--ca/--cert/--key``). Facts behind the rules (measured with eclipse-zenoh 1.10.2): the router's own
session is not filtered by its ACL; a query a world may not make ends at once with no reply and no
error; replies need the ``reply`` message allowed on their key; liveliness tokens, liveliness
subscribers and queries are ACL'd like the rest; the ACL has no per-user key template, so each world
gets its own rule, subject and policy.
"""

import base64
import json
import os
import secrets
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from unity_protocol import keys

ALL_MESSAGES = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
]
SERVER_CN = "bcssn-sim-router"
"""Common name of the server certificate; a second server (serve --connect) recognises its upstream by it."""
SERVER_USER = "bcssn-server"


@dataclass(frozen=True)
class Certificates:
    """PEM paths: the CA every peer trusts, and the server's certificate and key."""

    ca: Path
    cert: Path
    key: Path


def make_throwaway_pki(directory: Path) -> Certificates:
    """A CA and a server certificate (CN bcssn-sim-router, SAN localhost and 127.0.0.1), valid two days,
    made with the ``openssl`` command: for tests and trials only."""
    openssl = shutil.which("openssl")
    if openssl is None:
        raise RuntimeError("the openssl command is needed to make a throwaway PKI (apt-get install openssl)")
    directory.mkdir(parents=True, exist_ok=True)
    certs = Certificates(
        ca=directory / "ca-cert.pem", cert=directory / "server-cert.pem", key=directory / "server-key.pem"
    )
    ca_key, csr, extensions = directory / "ca-key.pem", directory / "server.csr", directory / "server.ext"

    def run(*args: str) -> None:
        done = subprocess.run([openssl, *args], capture_output=True, text=True, timeout=60)
        if done.returncode != 0:
            raise RuntimeError(f"openssl {args[0]} failed: {done.stderr.strip()[:400]}")

    for key in (ca_key, certs.key):
        run("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(key))
        key.chmod(0o600)
    run(
        "req",
        "-x509",
        "-new",
        "-key",
        str(ca_key),
        "-subj",
        "/CN=bcssn-sim throwaway CA",
        "-days",
        "2",
        "-sha256",
        "-addext",
        "basicConstraints=critical,CA:TRUE",
        "-addext",
        "keyUsage=critical,keyCertSign,cRLSign",
        "-out",
        str(certs.ca),
    )
    run("req", "-new", "-key", str(certs.key), "-subj", f"/CN={SERVER_CN}", "-out", str(csr))
    extensions.write_text(
        "basicConstraints=CA:FALSE\nkeyUsage=digitalSignature\nextendedKeyUsage=serverAuth\n"
        "subjectAltName=DNS:localhost,IP:127.0.0.1\n"
    )
    run(
        "x509",
        "-req",
        "-in",
        str(csr),
        "-CA",
        str(certs.ca),
        "-CAkey",
        str(ca_key),
        "-CAcreateserial",
        "-days",
        "2",
        "-sha256",
        "-extfile",
        str(extensions),
        "-out",
        str(certs.cert),
    )
    csr.unlink()
    extensions.unlink()
    return certs


def router_config(listen: list[str], certs: Certificates, users_file: Path | str, world_ids: list[str]) -> dict:
    """The server's session: a TLS router, user/password for everyone, and the per-world ACL. Relative paths are
    read relative to the config file (``bridge.session.zenoh_config``)."""
    rules = [
        _rule(f"world-{w}", ["ingress", "egress"], ALL_MESSAGES, [f"{keys.PREFIX}/world/{w}/**"]) for w in world_ids
    ]
    rules += [
        # what a world may send to the servers' keys, and hear back: asking only, never answering
        _rule(
            "server-keys-ask",
            ["ingress"],
            ["query", "liveliness_query", "declare_liveliness_subscriber", "declare_subscriber"],
            [f"{keys.PREFIX}/server/**"],
        ),
        _rule(
            "server-keys-hear", ["egress"], ["reply", "liveliness_token", "put", "delete"], [f"{keys.PREFIX}/server/**"]
        ),
        _rule("server-everything", ["ingress", "egress"], ALL_MESSAGES, [f"{keys.PREFIX}/**"]),
    ]
    subjects = [{"id": f"world-{w}", "usernames": [w]} for w in world_ids]
    subjects += [
        {"id": "server", "usernames": [SERVER_USER]},
        {"id": "upstream-router", "cert_common_names": [SERVER_CN]},
    ]
    policies = [
        {"id": f"world-{w}", "rules": [f"world-{w}", "server-keys-ask", "server-keys-hear"], "subjects": [f"world-{w}"]}
        for w in world_ids
    ]
    policies.append({"id": "servers", "rules": ["server-everything"], "subjects": ["server", "upstream-router"]})
    return {
        "mode": "router",
        "listen": {"endpoints": listen},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": str(certs.ca),
                    "listen_certificate": str(certs.cert),
                    "listen_private_key": str(certs.key),
                    "enable_mtls": False,
                }
            },
            "auth": {"usrpwd": {"dictionary_file": str(users_file)}},
        },
        "access_control": {
            "enabled": True,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        },
    }


def client_config(connect: list[str], ca: Path, user: str, password: str) -> dict:
    """A world's (or a second server's) session: trusts only ``ca`` (its certificate inside the file, so that the
    file alone is what a world machine needs), checks the server's name, logs in."""
    ca_base64 = base64.b64encode(Path(ca).read_bytes()).decode()
    return {
        "mode": "client",
        "connect": {"endpoints": connect},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tls": {"root_ca_certificate_base64": ca_base64, "verify_name_on_connect": True}},
            "auth": {"usrpwd": {"user": user, "password": password}},
        },
    }


def validate_user_name(world_id: str) -> None:
    """A world id is also its Zenoh user name: a valid world id without ':' (the passwords file's separator)."""
    keys.validate_world_id(world_id)
    if ":" in world_id:
        raise ValueError(f"world id {world_id!r} cannot be a Zenoh user name (no ':'): pick another world id")
    if world_id == SERVER_USER:
        raise ValueError(f"{SERVER_USER!r} is the server's user name; pick another world id")


def write_secure_setup(
    out: Path, world_ids: list[str], listen: str, certs: Certificates | None = None
) -> dict[str, Path]:
    """One folder per machine role under ``out``, each complete on its own, naming files by relative paths:

    - ``server/``: ``server.json5``, ``users.txt`` (every password), the server's certificate and key, the CA's
      certificate: the server machine's;
    - ``worlds/``: one ``world-{id}.json5`` per world, holding the CA's certificate inline and that world's
      password alone: hand each world its own file;
    - ``ca/``: the throwaway CA's key and certificate (unless ``certs`` are given): keep it, hand it to nobody.

    Files with secrets are mode 600. Returns name -> path (``server``, ``users``, ``ca``, and each world id)."""
    for world_id in world_ids:
        validate_user_name(world_id)
    server_dir, worlds_dir = out / "server", out / "worlds"
    for directory in (server_dir, worlds_dir):
        directory.mkdir(parents=True, exist_ok=True)
    certs = certs or make_throwaway_pki(out / "ca")
    local = Certificates(
        ca=server_dir / "ca-cert.pem", cert=server_dir / "server-cert.pem", key=server_dir / "server-key.pem"
    )
    for given, copy in ((certs.ca, local.ca), (certs.cert, local.cert), (certs.key, local.key)):
        _write_private(copy, Path(given).read_text())
    passwords = {name: secrets.token_urlsafe(18) for name in [SERVER_USER, *world_ids]}
    users = server_dir / "users.txt"
    _write_private(users, "".join(f"{name}:{password}\n" for name, password in passwords.items()))
    relative = Certificates(ca=Path(local.ca.name), cert=Path(local.cert.name), key=Path(local.key.name))
    written = {"users": users, "server": server_dir / "server.json5", "ca": local.ca}
    _write_private(written["server"], json.dumps(router_config([listen], relative, users.name, world_ids), indent=2))
    for name in world_ids:
        path = written[name] = worlds_dir / f"world-{name}.json5"
        _write_private(path, json.dumps(client_config([listen], local.ca, name, passwords[name]), indent=2))
    return written


def _rule(rule_id: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def _write_private(path: Path, text: str) -> None:
    """Credentials: mode 600, written to a temporary name and renamed, so no reader ever sees half a file."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
        os.chmod(tmp, 0o600)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
