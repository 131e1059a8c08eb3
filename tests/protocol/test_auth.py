"""CURVE authentication on real loopback sockets: key files, roles per message, refused peers counted."""
from __future__ import annotations

import os
import stat
import time
from typing import Callable, Iterator

import pytest
import zmq

from protocol.auth import (AuthError, Authenticator, ClientKeys, Security, generate_keys, load_client_keys,
                           load_server_keys, peer_role)
from protocol.control import ControlClient, request
from protocol.endpoints import derive_endpoints, free_tcp_base, is_loopback
from protocol.errors import TransportError
from protocol.messages import Kind, Message
from protocol.sockets import make_socket, make_sub, recv, recv_routed_with_role, send, send_routed

pytestmark = pytest.mark.timeout(60)
QUIET_S = 1.0  # how long "nothing arrives" is watched


@pytest.fixture
def keydir(tmp_path) -> str:
    path = str(tmp_path / "keys")
    generate_keys(path)
    return path


@pytest.fixture
def auth(ctx: zmq.Context, keydir: str) -> Iterator[Authenticator]:
    a = Authenticator(ctx, load_server_keys(keydir)).start()
    yield a
    a.stop()


def _stranger_keys(tmp_path, keydir: str) -> ClientKeys:
    """A well-formed key pair that the learner does not know, aimed at the right learner."""
    other = generate_keys(str(tmp_path / "other")).path
    k = load_client_keys(other, "actor")
    return ClientKeys(role="actor", public=k.public, secret=k.secret,
                      server_public=load_client_keys(keydir, "actor").server_public)


def _wait_until(pred: Callable[[], bool], timeout_s: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def _echo_once(router: zmq.Socket, timeout_s: float = 3.0):
    """Answer one request on ``router`` with a STATUS that names the sender's role; returns the role."""
    assert router.poll(int(timeout_s * 1000), zmq.POLLIN), "the server received nothing"
    identity, role, msg = recv_routed_with_role(router)
    send_routed(router, identity, Message(Kind.STATUS, sender="learner", meta={"role": role, "echo": msg.meta}))
    return role


# -- key files ---------------------------------------------------------------------------------

def test_generate_keys_writes_pairs_with_private_secrets(tmp_path) -> None:
    out = generate_keys(str(tmp_path / "k"))
    names = sorted(os.path.basename(f) for f in out.files)
    assert names == sorted(["learner.key", "learner.key_secret", "actor.key", "actor.key_secret",
                            "admin.key", "admin.key_secret"])
    assert sorted(os.listdir(out.path)) == names  # no temporary directory left over
    for f in out.files:
        mode = stat.S_IMODE(os.stat(f).st_mode)
        assert mode == (0o600 if f.endswith("_secret") else 0o644), (f, oct(mode))
    assert "actor hosts:  learner.key, actor.key, actor.key_secret" in out.hint()
    server = load_server_keys(out.path)
    actor, admin = load_client_keys(out.path, "actor"), load_client_keys(out.path, "admin")
    assert sorted(server.clients.values()) == ["actor", "admin"]
    assert server.clients[actor.public] == "actor" and server.clients[admin.public] == "admin"
    assert actor.server_public == admin.server_public == server.public
    assert server.secret.decode() not in repr(server) and actor.secret.decode() not in repr(actor)


def test_generate_keys_refuses_to_overwrite_unless_forced(tmp_path) -> None:
    path = str(tmp_path / "k")
    generate_keys(path)
    before = load_server_keys(path).public
    with pytest.raises(AuthError, match="already holds keys.*--force"):
        generate_keys(path)
    assert load_server_keys(path).public == before
    generate_keys(path, force=True)
    assert load_server_keys(path).public != before


def test_missing_and_malformed_key_files_say_what_to_do(tmp_path, keydir: str) -> None:
    with pytest.raises(AuthError, match=r"no key directory .*dpnet keys generate"):
        load_client_keys(str(tmp_path / "nowhere"), "actor")
    with pytest.raises(AuthError, match="unknown role 'root'"):
        load_client_keys(keydir, "root")
    # an actor host's directory: learner.key + actor.key + actor.key_secret only
    os.remove(os.path.join(keydir, "admin.key_secret"))
    os.remove(os.path.join(keydir, "learner.key_secret"))
    assert load_client_keys(keydir, "actor").role == "actor"
    with pytest.raises(AuthError, match=r"no admin.key_secret in .*: run `dpnet keys generate"):
        load_client_keys(keydir, "admin")
    with pytest.raises(AuthError, match=r"no learner.key_secret in "):
        load_server_keys(keydir)
    with open(os.path.join(keydir, "actor.key_secret"), "w", encoding="utf-8") as f:
        f.write("curve\n    public-key = \"short\"\n    secret-key = \"alsoshort\"\n")
    with pytest.raises(AuthError, match="actor.key_secret holds a malformed key"):
        load_client_keys(keydir, "actor")
    with open(os.path.join(keydir, "actor.key_secret"), "w", encoding="utf-8") as f:
        f.write("hello\n")
    with pytest.raises(AuthError, match="actor.key_secret is not a key file"):
        load_client_keys(keydir, "actor")


def test_server_keys_need_a_client_key(tmp_path, keydir: str) -> None:
    os.remove(os.path.join(keydir, "admin.key"))
    assert list(load_server_keys(keydir).clients.values()) == ["actor"]
    os.remove(os.path.join(keydir, "actor.key"))
    with pytest.raises(AuthError, match="no client keys"):
        load_server_keys(keydir)


def test_is_loopback() -> None:
    for a in ("tcp://127.0.0.1:5555", "tcp://127.3.2.1:1", "tcp://localhost:5555", "tcp://[::1]:5555",
              "ipc:///tmp/learner", "inproc://x"):
        assert is_loopback(a), a
    for a in ("tcp://0.0.0.0:5555", "tcp://*:5555", "tcp://10.1.2.3:5555", "tcp://learner.example:5555",
              "tcp://[::]:5555", "tcp://eth0:5555", "nonsense"):
        assert not is_loopback(a), a


# -- CURVE on loopback sockets ---------------------------------------------------------------

def test_roles_reach_the_server_per_message(ctx: zmq.Context, auth: Authenticator, keydir: str) -> None:
    eps = derive_endpoints(free_tcp_base())
    router = make_socket(ctx, zmq.ROUTER, eps.control, bind=True, security=auth.security)
    for role in ("actor", "admin"):
        dealer = make_socket(ctx, zmq.DEALER, eps.control, bind=False,
                             security=Security.client(load_client_keys(keydir, role)))
        send(dealer, Message(Kind.STATUS, sender=role, meta={"n": 1}))
        assert _echo_once(router) == role
        assert dealer.poll(3000, zmq.POLLIN)
        assert recv(dealer).meta == {"role": role, "echo": {"n": 1}}
        dealer.close(0)
    assert auth.unauthenticated == 0
    router.close(0)


def test_request_with_client_keys(ctx: zmq.Context, auth: Authenticator, keydir: str) -> None:
    import threading

    eps = derive_endpoints(free_tcp_base())
    router = make_socket(ctx, zmq.ROUTER, eps.control, bind=True, security=auth.security)
    seen = []
    t = threading.Thread(target=lambda: seen.append(_echo_once(router)))
    t.start()
    reply = request(eps.control, Message(Kind.STATUS), timeout_s=3,
                    security=Security.client(load_client_keys(keydir, "admin")))
    t.join(5)
    assert seen == ["admin"] and reply.meta["role"] == "admin"
    router.close(0)


@pytest.mark.parametrize("client", ["plain", "stranger", "wrong-learner-key"])
def test_unauthenticated_requests_get_nothing_and_are_counted(ctx: zmq.Context, auth: Authenticator, keydir: str,
                                                               tmp_path, client: str) -> None:
    eps = derive_endpoints(free_tcp_base())
    router = make_socket(ctx, zmq.ROUTER, eps.control, bind=True, security=auth.security)
    if client == "plain":
        security = None
    elif client == "stranger":
        security = Security.client(_stranger_keys(tmp_path, keydir))
    else:  # a real actor key, but expecting some other learner
        k = load_client_keys(keydir, "actor")
        security = Security.client(ClientKeys("actor", k.public, k.secret, _stranger_keys(tmp_path, keydir).public))
    with pytest.raises(TransportError, match="no answer"):
        request(eps.control, Message(Kind.STATUS), timeout_s=QUIET_S, ctx=ctx, security=security)
    assert not router.poll(0, zmq.POLLIN)
    assert _wait_until(lambda: auth.unauthenticated >= 1), "the refused handshake was not counted"
    router.close(0)


@pytest.mark.parametrize("client", ["plain", "stranger"])
def test_a_refused_control_client_keeps_retrying_and_stops_on_request(ctx: zmq.Context, auth: Authenticator,
                                                                     keydir: str, tmp_path, client: str) -> None:
    """An actor whose keys the learner refuses must not hang in a send: it counts missed beats,
    reconnects with backoff, never sees a WELCOME, and its thread ends when asked."""
    eps = derive_endpoints(free_tcp_base())
    router = make_socket(ctx, zmq.ROUTER, eps.control, bind=True, security=auth.security)
    security = None if client == "plain" else Security.client(_stranger_keys(tmp_path, keydir))
    cc = ControlClient(ctx, eps.control, "actor", "a-refused", heartbeat_s=0.05, liveness=2,
                       backoff_s=(0.02, 0.05), security=security)
    cc.start()
    try:
        assert _wait_until(lambda: cc.reconnects >= 5, timeout_s=20), f"only {cc.reconnects} reconnects"
        assert not cc.connected.is_set() and not router.poll(0, zmq.POLLIN)
        cc.post(Message(Kind.GOODBYE, sender="a-refused"))  # cannot leave; must not block stop()
    finally:
        cc.stop(timeout_s=5)
    assert not cc._thread.is_alive()
    router.close(0)


def test_push_from_an_unknown_peer_never_reaches_a_curve_pull(ctx: zmq.Context, auth: Authenticator,
                                                              keydir: str, tmp_path) -> None:
    eps = derive_endpoints(free_tcp_base())
    pull = make_socket(ctx, zmq.PULL, eps.trajectories, bind=True, security=auth.security)
    plain = make_socket(ctx, zmq.PUSH, eps.trajectories, bind=False)
    stranger = make_socket(ctx, zmq.PUSH, eps.trajectories, bind=False,
                           security=Security.client(_stranger_keys(tmp_path, keydir)))
    actor = make_socket(ctx, zmq.PUSH, eps.trajectories, bind=False,
                        security=Security.client(load_client_keys(keydir, "actor")))
    for sock, who in ((plain, "plain"), (stranger, "stranger")):
        try:  # queued on the connecting side; the handshake never completes, so it never leaves
            sock.send_multipart([who.encode()], flags=zmq.NOBLOCK)
        except zmq.Again:
            pass
    send(actor, Message(Kind.TRAJECTORY, sender="a-1", seq=7))
    got = []
    deadline = time.monotonic() + QUIET_S + 1
    while time.monotonic() < deadline:
        if pull.poll(100, zmq.POLLIN):
            frames = pull.recv_multipart(copy=False)
            got.append((peer_role(frames[-1]), frames))
    assert len(got) >= 1 and all(role == "actor" for role, _ in got)
    assert all(bytes(f[0].buffer) not in (b"plain", b"stranger") for _, f in got)
    assert _wait_until(lambda: auth.unauthenticated >= 2), auth.unauthenticated
    for s in (plain, stranger, actor, pull):
        s.close(0)


def test_curve_pub_delivers_to_authenticated_sub_only(ctx: zmq.Context, auth: Authenticator, keydir: str,
                                                      tmp_path) -> None:
    eps = derive_endpoints(free_tcp_base())
    pub = make_socket(ctx, zmq.PUB, eps.parameters, bind=True, security=auth.security)
    good = make_sub(ctx, eps.parameters, security=Security.client(load_client_keys(keydir, "actor")))
    plain = make_sub(ctx, eps.parameters)
    stranger = make_sub(ctx, eps.parameters, security=Security.client(_stranger_keys(tmp_path, keydir)))
    deadline = time.monotonic() + 5
    while not good.poll(0, zmq.POLLIN) and time.monotonic() < deadline:  # until the subscription is in place
        send(pub, Message(Kind.PARAMETERS, sender="learner", policy_version=1))
        time.sleep(0.05)
    assert recv(good).policy_version == 1
    for _ in range(5):
        send(pub, Message(Kind.PARAMETERS, sender="learner", policy_version=2))
    time.sleep(QUIET_S / 2)
    assert not plain.poll(0, zmq.POLLIN) and not stranger.poll(0, zmq.POLLIN)
    assert _wait_until(lambda: auth.unauthenticated >= 2)
    for s in (good, plain, stranger, pub):
        s.close(0)


def test_security_none_is_plain_tcp(ctx: zmq.Context) -> None:
    import threading

    eps = derive_endpoints(free_tcp_base())
    router = make_socket(ctx, zmq.ROUTER, eps.control, bind=True, security=None)
    seen = []
    t = threading.Thread(target=lambda: seen.append(_echo_once(router)))
    t.start()
    reply = request(eps.control, Message(Kind.STATUS), timeout_s=3, security=None)
    t.join(5)
    assert seen == [None] and reply.meta["role"] is None
    pub = make_socket(ctx, zmq.PUB, eps.parameters, bind=True)
    sub = make_sub(ctx, eps.parameters, security=None)
    deadline = time.monotonic() + 5
    while not sub.poll(0, zmq.POLLIN) and time.monotonic() < deadline:
        send(pub, Message(Kind.PARAMETERS, sender="learner", policy_version=3))
        time.sleep(0.05)
    assert recv(sub).policy_version == 3
    for s in (router, pub, sub):
        s.close(0)


def test_a_secured_socket_needs_a_running_authenticator(ctx: zmq.Context, keydir: str) -> None:
    auth = Authenticator(ctx, load_server_keys(keydir))
    with pytest.raises(AuthError, match="not running"):
        make_socket(ctx, zmq.ROUTER, derive_endpoints(free_tcp_base()).control, bind=True, security=auth.security)
    with auth:
        with pytest.raises(AuthError, match="only one per zmq.Context"):
            Authenticator(ctx, load_server_keys(keydir)).start()
    with pytest.raises(ValueError):
        Security()


def test_cli_keys_generate(tmp_path, capsys) -> None:
    from deploy.cli import main

    path = str(tmp_path / "k")
    assert main(["keys", "generate", path]) == 0
    out = capsys.readouterr().out
    assert f"wrote {os.path.join(path, 'actor.key_secret')}" in out and "actor hosts:" in out
    assert main(["keys", "generate", path]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["keys", "generate", path, "--force"]) == 0
    assert load_client_keys(path, "admin").role == "admin"
