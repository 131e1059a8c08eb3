"""Authentication of learner connections with ZeroMQ CURVE (issue 12).

CURVE encrypts every connection and proves who is on each end; the crypto is libzmq's, the key
files are pyzmq's certificate format (:mod:`zmq.auth`). One key directory holds:

- ``learner.key`` / ``learner.key_secret``: the learner's key pair (the secret stays on the learner);
- ``actor.key`` / ``actor.key_secret``: shared by every actor host;
- ``admin.key`` / ``admin.key_secret``: for ``dpnet submit|status|cancel|watch``.

The learner loads :func:`load_server_keys`, starts one :class:`Authenticator` on its context and
creates its sockets with ``security=auth.security``: a client whose public key is not ``actor.key``
or ``admin.key`` is refused during the handshake, and every message from an accepted client carries
its role as the ZAP ``User-Id`` (read it with :func:`peer_role`). Clients load
:func:`load_client_keys` and pass ``security=Security.client(keys)``.

Refused handshakes (unknown key, no CURVE at all, wrong learner key) are counted in
:attr:`Authenticator.unauthenticated` from socket monitor events; a refused peer never delivers
a message, so the learner has nothing else to count.
"""
from __future__ import annotations

import logging
import os
import queue
import shutil
import stat
import tempfile
import threading
from dataclasses import dataclass, field
from typing import Mapping, Optional

import zmq
import zmq.auth
from zmq.auth.thread import ThreadAuthenticator
from zmq.utils import z85
from zmq.utils.monitor import recv_monitor_message

from protocol.errors import TransportError

log = logging.getLogger(__name__)

ROLES = ("actor", "admin")
SERVER_NAME = "learner"
DEFAULT_DOMAIN = "dpnet"
_FAILED_EVENTS = (zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL | zmq.EVENT_HANDSHAKE_FAILED_AUTH
                  | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL)


class AuthError(TransportError):
    """Keys are missing, malformed or mismatched, or the authenticator cannot start; the text says
    which file and how to fix it."""


@dataclass(frozen=True)
class KeyDir:
    """What :func:`generate_keys` wrote."""

    path: str
    files: tuple[str, ...]

    def hint(self) -> str:
        """Which files go to which host."""
        d = self.path
        return (f"learner host: all of {d} (it needs learner.key_secret, actor.key and admin.key)\n"
                f"actor hosts:  learner.key, actor.key, actor.key_secret (never learner.key_secret)\n"
                f"admin hosts:  learner.key, admin.key, admin.key_secret (for submit/status/cancel/watch)\n"
                "copy them over a secure channel; *.key_secret files must stay private (mode 0600)")


@dataclass(frozen=True)
class ServerKeys:
    """The learner's key pair and the client public keys it accepts, each with its role."""

    public: bytes
    secret: bytes = field(repr=False)
    clients: Mapping[bytes, str]  # z85 public key -> role


@dataclass(frozen=True)
class ClientKeys:
    """One client's key pair, its role, and the learner's public key it expects."""

    role: str
    public: bytes
    secret: bytes = field(repr=False)
    server_public: bytes


def _names() -> tuple[str, ...]:
    return tuple(f"{n}{ext}" for n in (SERVER_NAME, *ROLES) for ext in (".key", ".key_secret"))


def generate_keys(path: str, force: bool = False) -> KeyDir:
    """Write a fresh learner key pair and one key pair per role into ``path`` (created if missing).

    Secret files get mode 0600. Files are written in a private temporary directory and moved into
    place, so a secret is never readable by others, not even briefly.

    Raises:
        AuthError: if ``path`` already holds keys and ``force`` is false, or cannot be written.
    """
    names = _names()
    existing = [n for n in names if os.path.exists(os.path.join(path, n))]
    if existing and not force:
        raise AuthError(f"{path} already holds keys ({', '.join(existing)}); pass --force to replace them "
                        "(every actor and admin host then needs the new files)")
    try:
        os.makedirs(path, mode=0o700, exist_ok=True)
        tmp = tempfile.mkdtemp(prefix=".keys-", dir=path)
        try:
            for name in (SERVER_NAME, *ROLES):
                pub_file, sec_file = zmq.auth.create_certificates(tmp, name)
                os.chmod(sec_file, 0o600)
                os.chmod(pub_file, 0o644)
            for n in names:
                os.replace(os.path.join(tmp, n), os.path.join(path, n))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    except OSError as exc:
        raise AuthError(f"cannot write keys to {path}: {exc}") from exc
    return KeyDir(path=path, files=tuple(os.path.join(path, n) for n in names))


def _load(path: str, name: str, secret: bool) -> tuple[bytes, Optional[bytes]]:
    """Read one certificate file and check its keys (40-character z85, secret matching public)."""
    if not os.path.isdir(path):
        raise AuthError(f"no key directory {path}: run `dpnet keys generate {path}` on the learner host "
                        "and copy the files this host needs")
    filename = os.path.join(path, name)
    if not os.path.isfile(filename):
        raise AuthError(f"no {name} in {path}: run `dpnet keys generate {path}` "
                        "(or copy the file from the learner host's key directory)")
    try:
        public, sec = zmq.auth.load_certificate(filename)
    except (OSError, ValueError) as exc:
        raise AuthError(f"{filename} is not a key file ({exc}): regenerate it with `dpnet keys generate`") from exc
    try:
        for key in (public, sec) if sec is not None else (public,):
            if len(key) != 40 or len(z85.decode(key)) != 32:
                raise ValueError("wrong length")
        if secret:
            if sec is None:
                raise AuthError(f"{filename} holds no secret key: copy the right file from the learner host")
            if zmq.curve_public(sec) != public:
                raise ValueError("its public and secret keys do not belong together")
    except (ValueError, KeyError, zmq.ZMQError) as exc:
        raise AuthError(f"{filename} holds a malformed key ({exc}): regenerate it with `dpnet keys generate`") from exc
    if secret and os.stat(filename).st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        log.warning("%s is readable by other users: chmod 600 %s", filename, filename)
    return public, sec


def load_client_keys(path: str, role: str) -> ClientKeys:
    """Load ``ROLE.key_secret`` and ``learner.key`` from ``path`` for a client (actor or admin).

    Raises:
        AuthError: for an unknown role or a missing or malformed file (the text names it).
    """
    if role not in ROLES:
        raise AuthError(f"unknown role {role!r}: expected one of {', '.join(ROLES)}")
    public, secret = _load(path, f"{role}.key_secret", secret=True)
    server_public, _ = _load(path, f"{SERVER_NAME}.key", secret=False)
    assert secret is not None
    return ClientKeys(role=role, public=public, secret=secret, server_public=server_public)


def load_server_keys(path: str) -> ServerKeys:
    """Load the learner's key pair and the public keys of the roles present (``actor.key``, ``admin.key``).

    Raises:
        AuthError: if ``learner.key_secret`` is missing or malformed, no client key is present, or
            two roles share one key.
    """
    public, secret = _load(path, f"{SERVER_NAME}.key_secret", secret=True)
    assert secret is not None
    clients: dict[bytes, str] = {}
    for role in ROLES:
        if not os.path.isfile(os.path.join(path, f"{role}.key")):
            continue
        key, _ = _load(path, f"{role}.key", secret=False)
        if key in clients or key == public:
            raise AuthError(f"{path}/{role}.key repeats another key: regenerate with `dpnet keys generate --force`")
        clients[key] = role
    if not clients:
        raise AuthError(f"no client keys ({', '.join(r + '.key' for r in ROLES)}) in {path}: "
                        f"run `dpnet keys generate {path}`")
    return ServerKeys(public=public, secret=secret, clients=clients)


def secure_server(sock: zmq.Socket, keys: ServerKeys, domain: str = DEFAULT_DOMAIN) -> None:
    """Make ``sock`` a CURVE server checked by the ZAP handler of ``domain`` (call before bind).

    The socket refuses every client while no :class:`Authenticator` runs on its context
    (ZAP_ENFORCE_DOMAIN), so a forgotten authenticator fails closed.
    """
    sock.curve_server = True
    sock.curve_secretkey = keys.secret
    sock.curve_publickey = keys.public
    sock.zap_domain = domain.encode()
    sock.setsockopt(zmq.ZAP_ENFORCE_DOMAIN, 1)


def secure_client(sock: zmq.Socket, keys: ClientKeys, server_public: Optional[bytes] = None) -> None:
    """Make ``sock`` a CURVE client with ``keys``, expecting the learner's ``server_public`` key
    (default ``keys.server_public``); call before connect."""
    sock.curve_secretkey = keys.secret
    sock.curve_publickey = keys.public
    sock.curve_serverkey = server_public or keys.server_public


def peer_role(frame: zmq.Frame) -> Optional[str]:
    """The role of the peer that sent ``frame`` (received with ``copy=False``) on a secured socket,
    or None on a plain one."""
    try:
        return frame.get("User-Id") or None
    except zmq.ZMQError:
        return None


class _RoleZap(ThreadAuthenticator):
    """pyzmq's ZAP thread with the role of the client's key as User-Id."""

    def __init__(self, ctx: zmq.Context, clients: Mapping[bytes, str]) -> None:
        super().__init__(ctx, log=logging.getLogger("dpnet.zap"))
        self._clients = dict(clients)

    def callback(self, domain: str, key: bytes) -> bool:
        """Credentials provider: accept known client keys only (must never raise)."""
        return key in self._clients

    def curve_user_id(self, client_public_key: bytes) -> str:
        return self._clients.get(z85.encode(client_public_key), "")


class Authenticator:
    """The learner's gatekeeper: ZAP for CURVE client keys and a count of refused handshakes.

    One per :class:`zmq.Context` (ZeroMQ allows one ZAP handler per context). Use as a context
    manager or call :meth:`start` / :meth:`stop`; stop it before ``ctx.term()``.
    """

    def __init__(self, ctx: zmq.Context, keys: ServerKeys, domain: str = DEFAULT_DOMAIN) -> None:
        self.ctx = ctx
        self.keys = keys
        self.domain = domain
        self._zap = _RoleZap(ctx, keys.clients)
        self._lock = threading.Lock()
        self._refused = 0
        self._new: "queue.Queue[zmq.Socket]" = queue.Queue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._monitor, name="dpnet-auth-monitor", daemon=True)
        self._seq = 0

    @property
    def security(self) -> "Security":
        """Pass as ``security=`` to :func:`protocol.sockets.make_socket` for the learner's sockets."""
        return Security.server(self)

    @property
    def unauthenticated(self) -> int:
        """Handshakes refused so far on watched sockets (unknown key, no CURVE, wrong learner key).

        A refused client retries on its reconnect interval, so this counts attempts, not peers."""
        with self._lock:
            return self._refused

    def start(self) -> "Authenticator":
        """Start the ZAP handler and the monitor thread.

        Raises:
            AuthError: if another ZAP handler already runs on this context.
        """
        try:
            self._zap.start()
        except zmq.ZMQError as exc:
            self._zap.stop()
            raise AuthError(f"cannot start the authenticator: {exc} (only one per zmq.Context)") from exc
        self._zap.configure_curve_callback(self.domain, credentials_provider=self._zap)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the monitor thread and the ZAP handler (idempotent)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self._zap.stop()

    def __enter__(self) -> "Authenticator":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def watch(self, sock: zmq.Socket) -> None:
        """Count refused handshakes on ``sock`` (call from the thread that owns it, before bind).

        Raises:
            AuthError: if the authenticator is not running (a secured socket would refuse everyone).
        """
        if self._stop.is_set() or not self._thread.is_alive():
            raise AuthError("the Authenticator is not running: start() it before creating secured sockets")
        with self._lock:
            self._seq += 1
            addr = f"inproc://dpnet-auth-monitor-{id(self)}-{self._seq}"
        self._new.put(sock.get_monitor_socket(_FAILED_EVENTS | zmq.EVENT_MONITOR_STOPPED, addr))

    def _monitor(self) -> None:
        poller = zmq.Poller()
        monitors: list[zmq.Socket] = []
        try:
            while not self._stop.is_set():
                while not self._new.empty():
                    m = self._new.get_nowait()
                    monitors.append(m)
                    poller.register(m, zmq.POLLIN)
                for m, _ in poller.poll(100):
                    try:
                        event = recv_monitor_message(m, zmq.NOBLOCK)["event"]
                    except (zmq.Again, ValueError):
                        continue
                    if event & _FAILED_EVENTS:
                        with self._lock:
                            self._refused += 1
                    elif event == zmq.EVENT_MONITOR_STOPPED:  # the watched socket was closed
                        poller.unregister(m)
                        monitors.remove(m)
                        m.close(0)
        except zmq.ZMQError as exc:  # the context was destroyed under us
            if exc.errno not in (zmq.ETERM, zmq.ENOTSOCK):
                log.error("authentication monitor stopped: %s", exc)
        finally:
            for m in monitors:
                m.close(0)


class Security:
    """How one socket is secured: ``Security.server(authenticator)`` for the learner's (bound)
    sockets, ``Security.client(keys)`` for actors' and CLIs' (connecting) sockets."""

    def __init__(self, authenticator: Optional[Authenticator] = None, client_keys: Optional[ClientKeys] = None) -> None:
        if (authenticator is None) == (client_keys is None):
            raise ValueError("Security needs exactly one of authenticator (server) or client_keys (client)")
        self.authenticator = authenticator
        self.client_keys = client_keys

    @classmethod
    def server(cls, authenticator: Authenticator) -> "Security":
        """CURVE server side, checked and counted by ``authenticator``."""
        return cls(authenticator=authenticator)

    @classmethod
    def client(cls, keys: ClientKeys) -> "Security":
        """CURVE client side with ``keys``."""
        return cls(client_keys=keys)

    @property
    def is_server(self) -> bool:
        """Whether this secures a learner (server) socket."""
        return self.authenticator is not None

    def apply(self, sock: zmq.Socket) -> None:
        """Set the CURVE options on ``sock`` (and watch it, server side); call before bind/connect."""
        if self.authenticator is not None:
            secure_server(sock, self.authenticator.keys, self.authenticator.domain)
            self.authenticator.watch(sock)
        else:
            assert self.client_keys is not None
            secure_client(sock, self.client_keys)

    def __repr__(self) -> str:
        return "Security.server(...)" if self.is_server else f"Security.client(role={self.client_keys.role!r})"
