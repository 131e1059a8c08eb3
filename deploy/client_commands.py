"""The admin client commands: `dpnet submit`, `dpnet status` and `dpnet cancel`, one request each on a
learner's control socket (CURVE-authenticated with an admin key when ``--keys`` is given)."""
from __future__ import annotations

import argparse
import json
import os
from typing import Optional

from deploy.cli import _fail, _load_checked


def _client_request(args: argparse.Namespace, kind, meta: dict) -> Optional[dict]:
    from protocol.control import request
    from protocol.endpoints import derive_endpoints
    from protocol.errors import ProtocolError, TransportError
    from protocol.messages import Kind, Message

    from protocol.auth import Security, load_client_keys

    try:
        security = Security.client(load_client_keys(args.keys, "admin")) if args.keys else None
        reply = request(derive_endpoints(args.learner).control, Message(kind, meta=meta), timeout_s=args.timeout,
                        security=security)
    except (TransportError, ProtocolError, ValueError) as exc:
        _fail(str(exc))
        return None
    if reply.kind == Kind.ERROR:
        _fail(str(reply.meta.get("error")))
        return None
    return reply.meta


def cmd_submit(args: argparse.Namespace) -> int:
    """`dpnet submit`: validate here, send, print the run id."""
    from curricula.validate import ConfigError
    from protocol.messages import Kind

    from curricula.source import read_config_text

    try:
        text = read_config_text(args.config)  # the text checked is the text sent
        _load_checked(args.config)
    except ConfigError as exc:
        return _fail(str(exc))
    meta = _client_request(args, Kind.SUBMIT, {"config": text, "source": os.path.basename(args.config)})
    if meta is None:
        return 1
    print(meta["run_id"])
    return 0


def _position(cur: dict) -> str:
    """``task LABEL`` (a sequential curriculum) or ``stage NAME`` (a staged one, whose tasks train together)."""
    stage = cur.get("curriculum/stage")
    return f"stage {stage}" if stage is not None else f"task {cur.get('curriculum/task')}"


def cmd_status(args: argparse.Namespace) -> int:
    """`dpnet status`: the learner's queue, current run and actors."""
    from protocol.messages import Kind

    meta = _client_request(args, Kind.STATUS, {})
    if meta is None:
        return 1
    if args.json:
        print(json.dumps(meta, indent=1))
        return 0
    cur = meta.get("current")
    if cur:
        print(f"running  {cur['run_id']}  {cur['name']}: {cur['env_steps']:,}/{cur['total_steps']:,} steps "
              f"({100 * cur['curriculum/progress']:.1f}%), {_position(cur)}, {cur['sps']:.0f} SPS")
    else:
        print("running  (nothing)")
    for q in meta.get("queued", []):
        print(f"queued   {q['run_id']}  {q['name']}")
    for f in meta.get("finished", []):
        print(f"{f['state']:<8} {f['run_id']}  {f['name']}")
    actors = meta.get("actors", [])
    print(f"actors   {sum(a['alive'] for a in actors)} alive of {len(actors)} known")
    return 0


def cmd_cancel(args: argparse.Namespace) -> int:
    """`dpnet cancel RUN_ID`."""
    from protocol.messages import Kind

    meta = _client_request(args, Kind.CANCEL, {"run_id": args.run_id})
    if meta is None:
        return 1
    print(f"cancelled {meta['cancelled']} ({meta['state']})")
    return 0
