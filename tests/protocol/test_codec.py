"""The wire codec: lossless round trips without copies, and one error type for every malformed input."""
from __future__ import annotations

import random
from typing import Any

import msgpack
import numpy as np
import pytest

from protocol.codec import decode, encode
from protocol.errors import ProtocolError
from protocol.messages import ALLOWED_DTYPES, MAX_HEADER_BYTES, PROTOCOL_VERSION, Kind, Message


def _header(**overrides: Any) -> dict[str, Any]:
    """A valid TRAJECTORY header without arrays; ``overrides`` replace (or, with None, remove) fields."""
    head: dict[str, Any] = {"v": PROTOCOL_VERSION, "k": int(Kind.TRAJECTORY), "s": "actor-0", "i": 0, "q": 0,
                            "p": 0, "m": {}, "a": []}
    for key, value in overrides.items():
        if value is None:
            head.pop(key)
        else:
            head[key] = value
    return head


def _pack(head: Any) -> bytes:
    return msgpack.packb(head, use_bin_type=True)


def _frames(msg: Message) -> list[bytes]:
    """Encoded frames as independent byte strings, as a receiver holds them."""
    return [bytes(f) for f in encode(msg)]


def _decode_error(frames: list, **kwargs: Any) -> str:
    """Decode ``frames``, insist on ProtocolError (ProtocolError only), return its text."""
    with pytest.raises(ProtocolError) as info:
        decode(frames, **kwargs)
    assert type(info.value) is ProtocolError
    return str(info.value)


# -- round trips -----------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", list(Kind), ids=lambda k: k.name)
def test_every_kind_round_trips_with_meta_and_arrays(kind: Kind) -> None:
    meta = {"task": "Room-5x5", "episodes": [{"return": 0.5, "length": 7}], "nested": {"a": [1, 2.5, None, True]},
            "unicode": "réseau ✓"}
    arrays = {"obs": np.arange(24, dtype=np.int16).reshape(2, 3, 4), "rewards": np.linspace(-1, 1, 6, dtype=np.float32)}
    msg = Message(kind, sender="actor-7", incarnation=3, seq=41, policy_version=12, meta=meta, arrays=arrays)
    out = decode(_frames(msg))
    assert out.kind is kind
    assert (out.sender, out.incarnation, out.seq, out.policy_version) == ("actor-7", 3, 41, 12)
    assert out.meta == meta
    assert list(out.arrays) == ["obs", "rewards"]
    for key, arr in arrays.items():
        assert out.arrays[key].dtype == arr.dtype
        np.testing.assert_array_equal(out.arrays[key], arr)


def test_message_without_arrays_is_one_frame() -> None:
    frames = encode(Message(Kind.HEARTBEAT, sender="a", meta={"x": 1}))
    assert len(frames) == 1
    out = decode(frames)
    assert out.kind is Kind.HEARTBEAT and out.arrays == {} and out.meta == {"x": 1}


@pytest.mark.parametrize("dtype", sorted(ALLOWED_DTYPES))
def test_every_allowed_dtype_round_trips(dtype: str) -> None:
    rng = np.random.default_rng(0)
    dt = np.dtype(dtype)
    if dt.kind == "b":
        arr = rng.random((3, 5)) > 0.5
    elif dt.kind == "f":
        arr = rng.standard_normal((3, 5)).astype(dt)
    else:
        info = np.iinfo(dt)
        arr = rng.integers(info.min, info.max, size=(3, 5), dtype=dt, endpoint=True)
    out = decode(_frames(Message(Kind.TRAJECTORY, arrays={"x": arr}))).arrays["x"]
    assert out.dtype == dt and out.shape == (3, 5)
    np.testing.assert_array_equal(out, arr)


@pytest.mark.parametrize("view", ["row_slice", "column_slice", "strided", "transpose", "negative_stride"])
def test_non_contiguous_arrays_decode_equal(view: str) -> None:
    base = np.arange(6 * 8 * 3, dtype=np.float64).reshape(6, 8, 3)
    arr = {
        "row_slice": base[::2],
        "column_slice": base[:, 1:5],
        "strided": base[1::2, ::3, ::2],
        "transpose": base.transpose(2, 0, 1),
        "negative_stride": base[::-1, :, ::-1],
    }[view]
    assert not arr.flags.c_contiguous
    out = decode(_frames(Message(Kind.PARAMETERS, arrays={"w": arr}))).arrays["w"]
    assert out.shape == arr.shape
    np.testing.assert_array_equal(out, arr)


@pytest.mark.parametrize("shape", [(0,), (0, 3), (3, 0, 2)])
def test_zero_size_arrays_keep_shape_and_dtype(shape: tuple[int, ...]) -> None:
    arr = np.zeros(shape, dtype=np.float32)
    frames = _frames(Message(Kind.TRAJECTORY, arrays={"trunc_obs": arr, "after": np.ones(2, np.int8)}))
    assert len(frames[1]) == 0
    out = decode(frames).arrays
    assert out["trunc_obs"].shape == shape and out["trunc_obs"].dtype == np.float32
    assert not out["trunc_obs"].flags.writeable
    np.testing.assert_array_equal(out["after"], [1, 1])


@pytest.mark.parametrize("value", [np.float32(2.5), np.array(7, dtype=np.int64), np.array(True)])
def test_zero_dimensional_arrays(value: Any) -> None:
    out = decode(_frames(Message(Kind.METRICS, arrays={"scalar": value}))).arrays["scalar"]
    assert out.shape == () and out.dtype == np.asarray(value).dtype
    assert out[()] == np.asarray(value)[()]


def test_decoded_arrays_are_read_only_views_on_the_frame() -> None:
    arr = np.arange(1000, dtype=np.float32).reshape(10, 100)
    head, body = _frames(Message(Kind.TRAJECTORY, arrays={"obs": arr}))
    frame = bytearray(body)  # a writable buffer: read-only must come from the decoder, not the frame
    out = decode([head, frame]).arrays["obs"]
    assert np.shares_memory(out, np.frombuffer(frame, dtype=np.uint8))
    assert not out.flags.writeable
    with pytest.raises(ValueError):
        out[0, 0] = -1.0
    frame[0:4] = np.float32(-5.0).tobytes()  # the decoded array sees the frame: no copy was made
    assert out[0, 0] == -5.0


def test_encoder_passes_contiguous_buffers_without_copy() -> None:
    arr = np.arange(64, dtype=np.int64)
    frames = encode(Message(Kind.TRAJECTORY, arrays={"a": arr}))
    assert np.shares_memory(np.frombuffer(frames[1], dtype=np.int64), arr)


# -- the encoder refuses what the decoder would refuse ---------------------------------------------

@pytest.mark.parametrize("arr", [np.array([object(), 1], dtype=object), np.array(["abcd"]),
                                 np.arange(3, dtype=">f8"), np.zeros(2, np.complex64)],
                         ids=["object", "unicode", "big-endian", "complex"])
def test_encoder_refuses_dtypes_off_the_allow_list(arr: np.ndarray) -> None:
    with pytest.raises(ProtocolError, match="allow-list"):
        encode(Message(Kind.TRAJECTORY, arrays={"x": arr}))


def test_encoder_refuses_keys_that_collide_as_strings() -> None:
    with pytest.raises(ProtocolError, match="twice"):
        encode(Message(Kind.PARAMETERS, arrays={1: np.zeros(1), "1": np.zeros(1)}))  # type: ignore[dict-item]


def test_encoder_refuses_meta_that_msgpack_cannot_carry() -> None:
    with pytest.raises(ProtocolError, match="not msgpack-able"):
        encode(Message(Kind.STATUS, meta={"bad": object()}))


# -- malformed input -------------------------------------------------------------------------------

def _good_frames() -> list[bytes]:
    return _frames(Message(Kind.TRAJECTORY, sender="a", arrays={"obs": np.arange(12, dtype=np.float32).reshape(3, 4),
                                                               "done": np.zeros(3, bool)}))


def test_empty_frame_list() -> None:
    assert "empty message" in _decode_error([])


def test_truncated_array_frame() -> None:
    head, obs, done = _good_frames()
    assert "needs 48 bytes, frame 1 has 47" in _decode_error([head, obs[:-1], done])


def test_extra_frame() -> None:
    text = _decode_error([*_good_frames(), b"\x00" * 4])
    assert "lists 2 arrays but 3 array frames arrived" in text


def test_missing_frame() -> None:
    head, obs, _done = _good_frames()
    assert "lists 2 arrays but 1 array frames arrived" in _decode_error([head, obs])


def test_random_bytes_as_header() -> None:
    rng = random.Random(1234)
    for _ in range(200):
        junk = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 64)))
        _decode_error([junk])
        _decode_error([junk, b"\x00" * rng.randint(0, 16)])


def test_random_bytes_after_a_valid_header() -> None:
    rng = random.Random(99)
    head = _pack(_header(a=[["x", "<f4", [4]]]))
    for _ in range(50):
        n = rng.choice([0, 1, 3, 15, 17, 64])
        _decode_error([head, bytes(rng.getrandbits(8) for _ in range(n))])
    assert decode([head, b"\x00" * 16]).arrays["x"].shape == (4,)


@pytest.mark.parametrize("value", [[1, 2, 3], "hello", 42, None, b"\x01"])
def test_header_that_is_msgpack_but_not_a_map(value: Any) -> None:
    text = _decode_error([_pack(value)])
    assert "map" in text or "msgpack" in text


def test_header_with_trailing_bytes() -> None:
    _decode_error([_pack(_header()) + b"\xc0"])


@pytest.mark.parametrize("version", [0, PROTOCOL_VERSION + 1, -1])
def test_wrong_protocol_version(version: int) -> None:
    text = _decode_error([_pack(_header(v=version))])
    assert f"protocol version {version} is not supported" in text


@pytest.mark.parametrize("version", ["1", 1.0, True])
def test_protocol_version_of_the_wrong_type(version: Any) -> None:
    assert "'v'" in _decode_error([_pack(_header(v=version))])


@pytest.mark.parametrize("kind", [0, 99, max(Kind) + 1, -3])
def test_unknown_kind(kind: int) -> None:
    assert f"unknown message kind {kind}" in _decode_error([_pack(_header(k=kind))])


@pytest.mark.parametrize("dtype", ["<U4", "|O", ">f8", "<c8", "<c16", "float32", "<M8[s]", "|V4"])
def test_dtype_off_the_allow_list(dtype: str) -> None:
    size = 16
    text = _decode_error([_pack(_header(a=[["x", dtype, [1]]])), b"\x00" * size])
    assert "not on the allow-list" in text and repr(dtype) in text


def test_allow_list_has_no_big_endian_object_or_complex_types() -> None:
    for d in ALLOWED_DTYPES:
        dt = np.dtype(d)
        assert dt.kind in "biuf" and not dt.hasobject and dt.byteorder in ("<", "|", "=")


@pytest.mark.parametrize("shape,nbytes", [([4], 12), ([2, 2], 20), ([], 0), ([], 8), ([0], 4), ([3, 0], 4)])
def test_shape_that_does_not_match_the_bytes(shape: list[int], nbytes: int) -> None:
    text = _decode_error([_pack(_header(a=[["x", "<f4", shape]])), b"\x00" * nbytes])
    assert f"has {nbytes}" in text


@pytest.mark.parametrize("shape", [[-1], [2, -4], [1.5], ["3"], [True], [None], [[2]], "12", 3, {"n": 1},
                                   [1] * 9])
def test_negative_or_non_int_shape_entries(shape: Any) -> None:
    assert "invalid shape" in _decode_error([_pack(_header(a=[["x", "|u1", shape]])), b"\x00"])


@pytest.mark.parametrize("shape", [[2**32, 2**32], [2**63], [2**64 - 1], [0, 2**64 - 1], [2**31, 2**31, 4]])
def test_shapes_whose_size_overflows(shape: list[int]) -> None:
    # np.prod in int64 would wrap some of these around to a small (even zero) byte count
    assert "impossibly large shape" in _decode_error([_pack(_header(a=[["x", "|u1", shape]])), b""])


@pytest.mark.parametrize("entry", [["x", "<f4"], ["x", "<f4", [1], "extra"], "x", [1, "<f4", [1]],
                                   ["x", 4, [1]]])
def test_malformed_schema_entries(entry: Any) -> None:
    assert "schema entry 1" in _decode_error([_pack(_header(a=[entry])), b"\x00" * 4])


def test_schema_and_meta_of_the_wrong_type() -> None:
    assert "'a'" in _decode_error([_pack(_header(a={"x": 1}))])
    assert "'m'" in _decode_error([_pack(_header(m=[1, 2]))])


def test_oversized_message() -> None:
    frames = _good_frames()
    total = sum(len(f) for f in frames)
    assert decode(frames, max_bytes=total).arrays["obs"].shape == (3, 4)
    assert f"exceeds the limit of {total - 1} bytes" in _decode_error(frames, max_bytes=total - 1)


def test_oversized_header() -> None:
    big = _pack(_header(m={"pad": "x" * MAX_HEADER_BYTES}))
    assert len(big) > MAX_HEADER_BYTES
    assert "header of" in _decode_error([big])


@pytest.mark.parametrize("missing", ["v", "k", "s", "i", "q", "p"])
def test_missing_required_header_fields(missing: str) -> None:
    assert f"missing field {missing!r}" in _decode_error([_pack(_header(**{missing: None}))])


@pytest.mark.parametrize("field,value", [("s", 5), ("i", "0"), ("q", 1.0), ("p", None), ("k", "TRAJECTORY")])
def test_header_fields_of_the_wrong_type(field: str, value: Any) -> None:
    head = _header()
    head[field] = value
    assert repr(field) in _decode_error([_pack(head)])


def test_duplicate_array_keys() -> None:
    head = _pack(_header(a=[["x", "|u1", [2]], ["x", "|u1", [2]]]))
    assert "'x' appears twice" in _decode_error([head, b"ab", b"cd"])


def test_header_with_non_string_map_keys_or_binary_values() -> None:
    _decode_error([_pack(_header(m={1: "a"}))])
    _decode_error([_pack(_header(s=b"raw-bytes"))])


@pytest.mark.parametrize("frame", [object(), 12, None])
def test_frames_that_are_not_buffers(frame: Any) -> None:
    head = _pack(_header(a=[["x", "|u1", [1]]]))
    assert "not a buffer" in _decode_error([head, frame])


def test_non_contiguous_buffer_frame() -> None:
    head = _pack(_header(a=[["x", "|u1", [4]]]))
    assert "contiguous" in _decode_error([head, memoryview(np.arange(8, dtype=np.uint8)[::2])])
