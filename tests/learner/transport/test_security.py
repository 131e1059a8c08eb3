"""The learner's CURVE rules: what each key role may ask, when a bind needs keys, and key errors at the CLI."""
from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import pytest
import zmq

from deploy.cli import main
from learner.transport.security import LearnerAuth, check_bind, denied
from protocol.auth import AuthError, generate_keys
from protocol.messages import Kind


@pytest.mark.parametrize("kind", [Kind.HELLO, Kind.HEARTBEAT, Kind.GOODBYE, Kind.METRICS, Kind.STATUS])
def test_an_actor_key_may_join_report_and_ask_status(kind: Kind) -> None:
    assert denied("actor", kind) is None


@pytest.mark.parametrize("kind", [Kind.SUBMIT, Kind.CANCEL])
def test_only_an_admin_key_may_submit_or_cancel(kind: Kind) -> None:
    text = denied("actor", kind)
    assert text is not None and f"role 'actor' may not send {kind.name}" in text and "admin" in text
    assert denied("admin", kind) is None
    assert denied(None, kind) is None  # plain TCP has no roles
    assert denied("", kind) is not None  # a secured peer without a known role is refused


def test_a_public_bind_needs_keys_or_insecure(caplog: pytest.LogCaptureFixture) -> None:
    for local in ("tcp://127.0.0.1:5555", "tcp://localhost:5555", "ipc:///tmp/x"):
        assert check_bind(local, None, insecure=False) is None
    assert check_bind("tcp://0.0.0.0:5555", "keys", insecure=False) is None
    text = check_bind("tcp://0.0.0.0:5555", None, insecure=False)
    assert text and "refusing to bind tcp://0.0.0.0:5555" in text and "--keys DIR" in text and "--insecure" in text
    with caplog.at_level(logging.WARNING):
        assert check_bind("tcp://10.0.0.1:5555", None, insecure=True) is None
    assert "WITHOUT authentication" in caplog.text


def test_learner_auth_is_inert_without_keys_and_names_a_bad_directory(tmp_path: Path) -> None:
    ctx = zmq.Context()
    try:
        plain = LearnerAuth(ctx, None)
        assert not plain.enabled and plain.security is None
        assert plain.counts() == {"denied": 0, "refused_unrolls": 0, "unauthenticated": 0}
        plain.stop()
        with pytest.raises(AuthError, match="no key directory .*dpnet keys generate"):
            LearnerAuth(ctx, str(tmp_path / "nope"))
        keys = generate_keys(str(tmp_path / "keys")).path
        auth = LearnerAuth(ctx, keys)
        assert auth.enabled and auth.security is not None and auth.security.is_server
        auth.stop()
    finally:
        ctx.destroy(linger=0)


def test_clients_with_unusable_keys_fail_with_the_file_named(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    keys = tmp_path / "keys"
    keys.mkdir()
    (keys / "learner.key").write_text("not a key\n")
    assert main(["status", "--learner", "tcp://127.0.0.1:5555", "--keys", str(keys)]) == 1
    assert "no admin.key_secret in" in capsys.readouterr().err
    # the actor in its own process (the command sets up logging for the whole process)
    out = subprocess.run([sys.executable, "-m", "deploy.cli", "actor", "--connect", "tcp://127.0.0.1:5555",
                          "--keys", str(tmp_path / "nope")], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "no key directory" in out.stderr, out.stderr
