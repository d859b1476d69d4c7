"""Where the server is by default, and free ports for the endpoints of tests and child processes.

No Zenoh here: a command that only spawns or waits for processes imports this without loading Zenoh.
"""

import socket

DEFAULT_ADDRESS = "127.0.0.1:7447"
DEFAULT_ENDPOINT = f"tcp/{DEFAULT_ADDRESS}"  # the server's router; TLS set-ups use tls/ on the same address


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port the OS said was free on ``host`` a moment ago (someone else may take it before it is used)."""
    with socket.socket() as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A tcp endpoint on a port the OS says is free now."""
    return f"tcp/{host}:{free_port(host)}"


# Zenoh's link protocols (zenoh's `LocatorInspector`s); an endpoint is <protocol>/<address>[?<metadata>][#<config>].
ZENOH_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "unixpipe", "serial", "vsock")


def check_endpoint(text: str) -> str:
    """``text`` when it has the shape of a Zenoh endpoint; else a ValueError that says the shape. Zenoh itself
    refuses a malformed one only when a session opens, with an error of its own Rust parser."""
    protocol, slash, rest = text.partition("/")
    address = rest.split("?", 1)[0].split("#", 1)[0]
    if not slash or protocol not in ZENOH_PROTOCOLS or not address:
        raise ValueError(
            f"{text!r} is not a Zenoh endpoint: <protocol>/<address> with protocol one of "
            f"{', '.join(ZENOH_PROTOCOLS)} (e.g. {DEFAULT_ENDPOINT})"
        )
    return text
