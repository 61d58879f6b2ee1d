"""The codec against the byte vectors of ../shared/kvp-protocol.md, fed whole, byte by byte and
with trailing bytes (the h11 way), plus hypothesis round trips and the fuzz invariant."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kvp_client.errors import LocalProtocolError, RemoteProtocolError
from kvp_client.protocol import (
    MAX_REQUEST_BYTES,
    MalformedRequest,
    ReadRequest,
    Reply,
    ReplyDecoder,
    RequestDecoder,
    UnknownModeRequest,
    WriteRequest,
    encode_read,
    encode_write,
    unknown_mode_reply,
)


def h(text: str) -> bytes:
    return bytes.fromhex(text)


# (case, message, bytes) from the shared note
REQUESTS = [
    ("read CORR_Z id 1", ReadRequest(1, "CORR_Z"), h("00 01 00 09 00 00 06 43 4F 52 52 5F 5A")),
    (
        "write CORR_Z=-0.75 id 2",
        WriteRequest(2, "CORR_Z", "-0.75"),
        h("00 02 00 10 01 00 06 43 4F 52 52 5F 5A 00 05 2D 30 2E 37 35"),
    ),
    (
        "write CORR_ON=TRUE id 3",
        WriteRequest(3, "CORR_ON", "TRUE"),
        h("00 03 00 10 01 00 07 43 4F 52 52 5F 4F 4E 00 04 54 52 55 45"),
    ),
]
REPLIES = [
    ("read reply 12.5", Reply(1, 0, "12.5", True), h("00 01 00 0A 00 00 04 31 32 2E 35 00 01 01")),
    (
        "write echo -0.75",
        Reply(2, 1, "-0.75", True),
        h("00 02 00 0B 01 00 05 2D 30 2E 37 35 00 01 01"),
    ),
    (
        "write failure echo 1",
        Reply(5, 1, "1", False, b"\x00\x01\x00"),
        h("00 05 00 07 01 00 01 31 00 01 00"),
    ),
    ("unknown variable read", Reply(6, 0, "", True), h("00 06 00 06 00 00 00 00 01 01")),
]
TRAILING = h("00 07 00 0A")  # the start of a next reply


@pytest.mark.parametrize(("case", "msg", "data"), REQUESTS, ids=[r[0] for r in REQUESTS])
def test_request_encodes_to_vector(case: str, msg: ReadRequest | WriteRequest, data: bytes) -> None:
    assert msg.encode() == data
    if isinstance(msg, ReadRequest):
        assert encode_read(msg.id, msg.name) == data
    else:
        assert encode_write(msg.id, msg.name, msg.value) == data


@pytest.mark.parametrize(("case", "msg", "data"), REPLIES, ids=[r[0] for r in REPLIES])
def test_reply_encodes_to_vector(case: str, msg: Reply, data: bytes) -> None:
    assert msg.encode() == data


@pytest.mark.parametrize(("case", "msg", "data"), REPLIES, ids=[r[0] for r in REPLIES])
@pytest.mark.parametrize("feeding", ["whole", "bytewise", "trailing"])
def test_reply_decodes_from_vector(case: str, msg: Reply, data: bytes, feeding: str) -> None:
    dec = ReplyDecoder()
    if feeding == "whole":
        got = dec.feed(data)
    elif feeding == "bytewise":
        got = []
        for i in range(len(data)):
            part = dec.feed(data[i : i + 1])
            assert part == [] or i == len(data) - 1
            got += part
    else:
        got = dec.feed(data + TRAILING)
        assert dec.pending == len(TRAILING)
    assert got == [msg]
    if feeding != "trailing":
        assert dec.pending == 0


@pytest.mark.parametrize(("case", "msg", "data"), REQUESTS, ids=[r[0] for r in REQUESTS])
@pytest.mark.parametrize("feeding", ["whole", "bytewise", "trailing"])
def test_request_decodes_from_vector(case: str, msg: object, data: bytes, feeding: str) -> None:
    dec = RequestDecoder()
    if feeding == "whole":
        got = dec.feed(data)
    elif feeding == "bytewise":
        got = [m for i in range(len(data)) for m in dec.feed(data[i : i + 1])]
    else:
        got = dec.feed(data + TRAILING)
    assert got == [msg]


def test_success_is_judged_by_the_last_tail_byte_only() -> None:
    # a compatible replacement server sends 00 00 00 on failure
    (r,) = ReplyDecoder().feed(h("00 05 00 07 01 00 01 31 00 00 00"))
    assert r.ok is False
    (r,) = ReplyDecoder().feed(h("00 05 00 07 01 00 01 31 00 00 01"))
    assert r.ok is True


def test_several_replies_in_one_chunk_come_out_in_order() -> None:
    data = b"".join(d for _, _, d in REPLIES)
    assert ReplyDecoder().feed(data) == [m for _, m, _ in REPLIES]


# named regression vectors: bytes a server may send that are not a reply
BAD_REPLIES = {
    "len_does_not_match_value_len": h("00 01 00 0B 00 00 04 31 32 2E 35 00 01 01"),
    "unknown_mode_4_byte_reply": h("00 09 00 00"),
    "mode_2_reply": h("00 01 00 0A 02 00 04 31 32 2E 35 00 01 01"),
    "len_below_minimum": h("13 37 00 02 DE AD BE EF"),
}


@pytest.mark.parametrize("name", list(BAD_REPLIES))
def test_bad_reply_raises_and_decoder_refuses_more(name: str) -> None:
    dec = ReplyDecoder()
    with pytest.raises(RemoteProtocolError):
        dec.feed(BAD_REPLIES[name])
    with pytest.raises(RemoteProtocolError, match="already failed"):
        dec.feed(REPLIES[0][2])


def test_unknown_mode_reply_is_id_and_two_zero_bytes() -> None:
    assert unknown_mode_reply(9) == h("00 09 00 00")


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        ("", None, "empty"),
        ("TRANSLÄ", None, "not ASCII"),
        ("A\nB", None, "control"),
        ("X", "1.5\x00", "control"),
        ("X", "µ", "not ASCII"),
        ("X", "1" * (MAX_REQUEST_BYTES - 9), "exceeds"),
        ("N" * (MAX_REQUEST_BYTES - 6), None, "exceeds"),
    ],
)
def test_local_errors_are_clear_and_nothing_is_truncated(
    name: str, value: str | None, match: str
) -> None:
    with pytest.raises(LocalProtocolError, match=match):
        if value is None:
            ReadRequest(1, name)
        else:
            WriteRequest(1, name, value)


def test_largest_request_fits_exactly() -> None:
    req = WriteRequest(1, "X", "1" * (MAX_REQUEST_BYTES - 10))
    assert len(req.encode()) == MAX_REQUEST_BYTES
    assert req.encode()[2:4] == (MAX_REQUEST_BYTES - 4).to_bytes(2, "big")


@pytest.mark.parametrize("rid", [-1, 65536, 1.0])
def test_ids_must_be_16_bit(rid: object) -> None:
    with pytest.raises(LocalProtocolError):
        ReadRequest(rid, "X")  # type: ignore[arg-type]


# server side: malformed input is reported, never raised
@pytest.mark.parametrize(
    "data",
    [
        h("00 01 00 00 00"),
        h("00 01 00 05 00 00 09 41 42"),
        h("00 01 00 03 00 00 00"),
        h("00 01 00 0A 01 00 01 41 00 09 41 42"),
    ],
    ids=["zero_len", "name_len_too_long", "empty_name", "value_len_mismatch"],
)
def test_request_decoder_reports_malformed_and_drops_the_buffer(data: bytes) -> None:
    dec = RequestDecoder()
    got = dec.feed(data + REQUESTS[0][2])
    assert len(got) == 1 and isinstance(got[0], MalformedRequest)
    assert dec.feed(REQUESTS[0][2]) == [REQUESTS[0][1]]  # usable afterwards


def test_request_decoder_reports_unknown_mode() -> None:
    assert RequestDecoder().feed(h("00 04 00 05 07 00 02 41 42")) == [UnknownModeRequest(4, 7)]


# property tests --------------------------------------------------------------------------------
names = st.text(st.characters(min_codepoint=0x21, max_codepoint=0x7E), min_size=1, max_size=40)
values = st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=60)
reply_values = st.text(st.characters(min_codepoint=0, max_codepoint=255), max_size=80)
replies = st.builds(
    Reply,
    st.integers(0, 65535),
    st.sampled_from([0, 1]),
    reply_values,
    st.booleans(),
).map(lambda r: Reply(r.id, r.mode, r.value, r.ok, b"\x00\x01\x01" if r.ok else b"\x00\x01\x00"))


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    return [data[a:b] for a, b in zip([0, *points], [*points, len(data)], strict=True)]


@given(st.lists(replies, max_size=8), st.lists(st.integers(0, 10_000), max_size=12))
@settings(max_examples=150, deadline=None)
def test_replies_round_trip_under_any_chunking(msgs: list[Reply], cuts: list[int]) -> None:
    data = b"".join(m.encode() for m in msgs)
    dec = ReplyDecoder()
    got = [r for chunk in _chunks(data, cuts) for r in dec.feed(chunk)]
    assert got == msgs
    assert dec.pending == 0


requests = st.one_of(
    st.builds(ReadRequest, st.integers(0, 65535), names),
    st.builds(WriteRequest, st.integers(0, 65535), names, values),
)


@given(st.lists(requests, max_size=8), st.lists(st.integers(0, 10_000), max_size=12))
@settings(max_examples=150, deadline=None)
def test_requests_round_trip_under_any_chunking(msgs: list[object], cuts: list[int]) -> None:
    data = b"".join(m.encode() for m in msgs)  # type: ignore[attr-defined]
    dec = RequestDecoder()
    assert [r for chunk in _chunks(data, cuts) for r in dec.feed(chunk)] == msgs


@given(st.binary(max_size=200), st.lists(st.integers(0, 1000), max_size=8))
@settings(max_examples=300, deadline=None)
def test_fuzz_any_bytes_give_replies_or_remote_protocol_error(data: bytes, cuts: list[int]) -> None:
    dec = ReplyDecoder()
    try:
        for chunk in _chunks(data, cuts):
            for r in dec.feed(chunk):
                assert isinstance(r, Reply)
                assert r.encode() in data  # a reply is exactly bytes that were received
    except RemoteProtocolError:
        pass


@given(st.binary(max_size=200), st.lists(st.integers(0, 1000), max_size=8))
@settings(max_examples=300, deadline=None)
def test_fuzz_request_decoder_never_raises(data: bytes, cuts: list[int]) -> None:
    dec = RequestDecoder()
    for chunk in _chunks(data, cuts):
        for m in dec.feed(chunk):
            assert isinstance(m, ReadRequest | WriteRequest | UnknownModeRequest | MalformedRequest)
