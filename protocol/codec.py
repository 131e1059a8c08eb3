"""Encode and decode multipart messages.

Frame 0 is a msgpack header::

    {"v": protocol version, "k": kind, "s": sender, "i": incarnation, "q": seq,
     "p": policy version, "m": meta mapping, "a": [[key, dtype, shape], ...]}

Frames 1..n are the raw C-contiguous buffers of the arrays listed in ``"a"``, in order. Encoding
hands zmq memoryviews of the arrays (no copy for contiguous arrays); decoding wraps each frame with
``np.frombuffer`` (no copy; the arrays are read-only). Decoding validates everything and raises
:class:`ProtocolError` only. No pickle anywhere.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence, Union

import msgpack
import numpy as np

from protocol.errors import ProtocolError
from protocol.messages import (
    ALLOWED_DTYPES,
    DEFAULT_MAX_MESSAGE_BYTES,
    MAX_HEADER_BYTES,
    PROTOCOL_VERSION,
    Kind,
    Message,
)

FrameLike = Union[bytes, bytearray, memoryview, Any]  # Any: zmq.Frame (has .buffer)
_MAX_NDIM = 8
_MAX_EXTENT = int(np.iinfo(np.intp).max)  # numpy's own limit on an array's nominal byte size


def encode(msg: Message) -> list[Any]:
    """Turn ``msg`` into a list of frames for ``socket.send_multipart(frames, copy=False)``.

    Non-contiguous arrays are made contiguous (the only copy); every other buffer is passed as a view.
    """
    schema = []
    buffers: list[Any] = []
    seen: set[str] = set()
    for key, arr in msg.arrays.items():
        if str(key) in seen:  # e.g. 1 and "1": the decoder would refuse the message
            raise ProtocolError(f"encode: array key {str(key)!r} appears twice")
        seen.add(str(key))
        a = np.asarray(arr)
        if a.dtype.str not in ALLOWED_DTYPES:
            raise ProtocolError(f"encode: array {key!r} has dtype {a.dtype} which is not on the allow-list")
        if not a.flags.c_contiguous:
            a = np.ascontiguousarray(a)
        schema.append([str(key), a.dtype.str, list(a.shape)])
        buffers.append(memoryview(a).cast("B") if a.size else b"")
    header = {
        "v": PROTOCOL_VERSION,
        "k": int(msg.kind),
        "s": str(msg.sender),
        "i": int(msg.incarnation),
        "q": int(msg.seq),
        "p": int(msg.policy_version),
        "m": msg.meta,
        "a": schema,
    }
    try:
        head = msgpack.packb(header, use_bin_type=True)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ProtocolError(f"encode: header of {msg.kind.name} is not msgpack-able: {exc}") from exc
    return [head, *buffers]


def _buffer(frame: FrameLike) -> memoryview:
    buf = getattr(frame, "buffer", frame)
    try:
        view = memoryview(buf)
    except TypeError as exc:
        raise ProtocolError(f"frame of type {type(frame).__name__} is not a buffer") from exc
    if not view.c_contiguous:
        raise ProtocolError("frame is not a contiguous buffer")
    return view


def _field(header: Mapping, key: str, typ: type, what: str) -> Any:
    if key not in header:
        raise ProtocolError(f"header: missing field {key!r} ({what})")
    val = header[key]
    if typ is int and (isinstance(val, bool) or not isinstance(val, int)):
        raise ProtocolError(f"header: field {key!r} ({what}) must be an integer, got {type(val).__name__}")
    if typ is not int and not isinstance(val, typ):
        raise ProtocolError(f"header: field {key!r} ({what}) must be {typ.__name__}, got {type(val).__name__}")
    return val


def decode(frames: Sequence[FrameLike], max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> Message:
    """Validate and decode a multipart message received with ``recv_multipart(copy=False)``.

    Raises:
        ProtocolError: on any malformed input -- missing or truncated frames, undecodable header,
            wrong protocol version, unknown kind, dtype not allowed, shape that does not match the
            frame's byte length, or a message larger than ``max_bytes``.
    """
    if not frames:
        raise ProtocolError("empty message: expected a header frame")
    views = [_buffer(f) for f in frames]
    total = sum(v.nbytes for v in views)
    if total > max_bytes:
        raise ProtocolError(f"message of {total} bytes exceeds the limit of {max_bytes} bytes")
    if views[0].nbytes > MAX_HEADER_BYTES:
        raise ProtocolError(f"header of {views[0].nbytes} bytes exceeds the limit of {MAX_HEADER_BYTES} bytes")
    try:
        header = msgpack.unpackb(views[0], raw=False, strict_map_key=True, max_bin_len=0, max_ext_len=0)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise ProtocolError(f"header frame is not valid msgpack: {type(exc).__name__}: {exc}") from exc
    if not isinstance(header, dict):
        raise ProtocolError(f"header must be a msgpack map, got {type(header).__name__}")
    version = _field(header, "v", int, "protocol version")
    if version != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol version {version} is not supported (this side speaks {PROTOCOL_VERSION})")
    kind_num = _field(header, "k", int, "message kind")
    try:
        kind = Kind(kind_num)
    except ValueError:
        raise ProtocolError(f"unknown message kind {kind_num}") from None
    meta = header.get("m", {})
    if not isinstance(meta, dict):
        raise ProtocolError(f"header: field 'm' (meta) must be a map, got {type(meta).__name__}")
    schema = header.get("a", [])
    if not isinstance(schema, list):
        raise ProtocolError("header: field 'a' (array schema) must be a list")
    if len(schema) != len(views) - 1:
        raise ProtocolError(f"{kind.name}: header lists {len(schema)} arrays but {len(views) - 1} array frames arrived")
    arrays: dict[str, np.ndarray] = {}
    for idx, (entry, view) in enumerate(zip(schema, views[1:]), start=1):
        key, arr = _decode_array(kind, idx, entry, view)
        if key in arrays:
            raise ProtocolError(f"{kind.name}: array key {key!r} appears twice")
        arrays[key] = arr
    return Message(
        kind=kind,
        sender=_field(header, "s", str, "sender"),
        incarnation=_field(header, "i", int, "incarnation"),
        seq=_field(header, "q", int, "sequence number"),
        policy_version=_field(header, "p", int, "policy version"),
        meta=meta,
        arrays=arrays,
    )


def _decode_array(kind: Kind, idx: int, entry: Any, view: memoryview) -> tuple[str, np.ndarray]:
    if not (isinstance(entry, list) and len(entry) == 3):
        raise ProtocolError(f"{kind.name}: schema entry {idx} must be [key, dtype, shape]")
    key, dtype_str, shape = entry
    if not isinstance(key, str) or not isinstance(dtype_str, str):
        raise ProtocolError(f"{kind.name}: schema entry {idx} must have a string key and dtype")
    if dtype_str not in ALLOWED_DTYPES:
        raise ProtocolError(f"{kind.name}: array {key!r} has dtype {dtype_str!r}, not on the allow-list")
    if (
        not isinstance(shape, list)
        or len(shape) > _MAX_NDIM
        or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape)
    ):
        raise ProtocolError(f"{kind.name}: array {key!r} has an invalid shape {shape!r}")
    dtype = np.dtype(dtype_str)
    # exact Python integers: np.prod would wrap around on hostile shapes; zero extents do not
    # exempt the others from numpy's size limit
    if dtype.itemsize * math.prod(max(d, 1) for d in shape) > _MAX_EXTENT:
        raise ProtocolError(f"{kind.name}: array {key!r} has an impossibly large shape {shape!r}")
    expected = dtype.itemsize * math.prod(shape)
    if view.nbytes != expected:
        raise ProtocolError(
            f"{kind.name}: array {key!r} of dtype {dtype_str} and shape {tuple(shape)} needs {expected} bytes, "
            f"frame {idx} has {view.nbytes}"
        )
    if expected == 0:
        arr = np.empty(shape, dtype=dtype)
    else:
        arr = np.frombuffer(view.cast("B") if view.format != "B" else view, dtype=dtype).reshape(shape)
    arr.flags.writeable = False  # a view on the received frame: receivers must not write into it
    return key, arr
