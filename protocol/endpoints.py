"""One address names a learner: the four sockets derive from it.

``tcp://HOST:PORT`` -> control ``PORT``, trajectories ``PORT+1``, parameters ``PORT+2``,
metrics ``PORT+3``. ``ipc:///path/name`` -> ``ipc:///path/name.control`` and so on. The learner binds
the derived endpoints, actors and CLIs connect to them, so a user only ever types one address.
"""
from __future__ import annotations

import ipaddress
import re
import socket
from dataclasses import dataclass

_TCP = re.compile(r"^tcp://(?P<host>\[[^\]]+\]|[^:/]+):(?P<port>\d+)$")
_OFFSETS = {"control": 0, "trajectories": 1, "parameters": 2, "metrics": 3}


@dataclass(frozen=True)
class Endpoints:
    """The four endpoints of one learner."""

    control: str
    trajectories: str
    parameters: str
    metrics: str


def derive_endpoints(address: str) -> Endpoints:
    """Derive the learner's four endpoints from ``address`` (``tcp://HOST:PORT`` or ``ipc://PATH``).

    Raises:
        ValueError: if the address is neither form, or a tcp port leaves no room for the offsets.
    """
    m = _TCP.match(address)
    if m:
        host, port = m.group("host"), int(m.group("port"))
        if not 1 <= port <= 65535 - 3:
            raise ValueError(f"address {address!r}: port must be in 1..65532 (the learner uses PORT..PORT+3)")
        return Endpoints(**{name: f"tcp://{host}:{port + off}" for name, off in _OFFSETS.items()})
    if address.startswith("ipc://") and len(address) > len("ipc://"):
        return Endpoints(**{name: f"{address}.{name}" for name in _OFFSETS})
    raise ValueError(f"address {address!r}: expected tcp://HOST:PORT or ipc://PATH")


def is_loopback(address: str) -> bool:
    """Whether ``address`` (``tcp://HOST:PORT``, ``ipc://PATH``, ``inproc://NAME``) is reachable only
    from this machine: ``127.0.0.0/8``, ``localhost``, ``[::1]``, ipc and inproc. Anything else
    (another host name, ``*``, ``0.0.0.0``, an interface name) counts as non-local.

    Used for the rule that a learner binds a non-loopback address only with keys or ``--insecure``.
    """
    if address.startswith(("ipc://", "inproc://")):
        return True
    m = re.match(r"^tcp://(?P<host>\[[^\]]+\]|[^:/]+)(:\d+)?$", address)
    if not m:
        return False
    host = m.group("host").strip("[]")
    if host.lower() == "localhost":
        return True
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return False
    mapped = getattr(ip, "ipv4_mapped", None)  # ::ffff:127.0.0.1
    return ip.is_loopback or bool(mapped and mapped.is_loopback)


def _ephemeral_range() -> tuple[int, int]:
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range", encoding="ascii") as f:
            lo, hi = (int(x) for x in f.read().split())
        return lo, hi
    except (OSError, ValueError):
        return 32768, 60999


def free_tcp_base(host: str = "127.0.0.1", attempts: int = 200) -> str:
    """Find a loopback ``tcp://host:PORT`` whose PORT..PORT+3 are all free right now (for local runs).

    The ports are picked below the kernel's ephemeral range: actors start connecting before the
    learner has bound, and a connect to a free port in the ephemeral range can be answered by the
    client's own source port (TCP self-connect), which then blocks the learner's bind.
    """
    import random

    lo, _hi = _ephemeral_range()
    rng = random.Random()
    for _ in range(attempts):
        port = rng.randrange(10000, max(10004, lo - 4))
        ok = True
        for off in range(0, 4):
            with socket.socket() as probe:
                try:
                    probe.bind((host, port + off))
                except OSError:
                    ok = False
                    break
        if ok:
            return f"tcp://{host}:{port}"
    raise RuntimeError("could not find four consecutive free loopback ports")
