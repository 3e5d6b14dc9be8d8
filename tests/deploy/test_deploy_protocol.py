"""Frames and the incremental parser, against the vendor's byte examples."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.deploy.wire.protocol import Frame, FrameParser

HEX = bytes.fromhex


# --- vendor vectors ------------------------------------------------------------------------
def test_read_request_of_twelve_motor_angles_matches_the_vendor_document():
    assert protocol.encode_read(0x50, 12) == HEX("55 00 09 02 50 0C 98 00 AA")


def test_reply_with_all_angles_0x80_matches_the_vendor_document():
    reply = HEX("55 00 14 12 50" + " 80" * 12 + " 89 00 AA")
    assert protocol.encode_reply(0x50, b"\x80" * 12) == reply
    assert FrameParser().feed(reply) == [Frame(0x12, 0x50, b"\x80" * 12)]


def test_battery_read_request_matches_the_vendor_library():
    # DOGZILLALib __read(0x01, 1): 255 - (9 + 2 + 1 + 1) = 0xF2
    assert protocol.encode_read(registers.BATTERY, 1) == HEX("55 00 09 02 01 01 F2 00 AA")


def test_write_frames_in_both_write_modes():
    # stand: LEN 9, CHK = 255 - (9 + 1 + 0x5D + 1) = 0x97; with mode 0x00 it is 0x98
    assert protocol.encode_write(0x5D, [1]) == HEX("55 00 09 01 5D 01 97 00 AA")
    assert protocol.encode_write(0x5D, [1], mode=protocol.MODE_WRITE_PDF) == HEX(
        "55 00 09 00 5D 01 98 00 AA"
    )
    with pytest.raises(ValueError):
        protocol.encode_write(0x5D, [1], mode=0x02)
    with pytest.raises(ValueError):
        protocol.encode_write(0x5D, [256])


@pytest.mark.parametrize("reg", registers.REGISTERS, ids=lambda r: r.name)
def test_round_trip_of_every_register(reg):
    data = bytes((i * 37 + reg.address) % 256 for i in range(reg.size))
    write = protocol.encode_write(reg.address, data)
    read = protocol.encode_read(reg.address, reg.size)
    reply = protocol.encode_reply(reg.address, data)
    assert len(write) == reg.size + 8 and write[2] == reg.size + 8
    frames = FrameParser().feed(write + read + reply)
    assert frames == [
        Frame(protocol.MODE_WRITE, reg.address, data),
        Frame(protocol.MODE_READ, reg.address, bytes([reg.size])),
        Frame(protocol.MODE_REPLY, reg.address, data),
    ]
    assert registers.register_name(reg.address) == reg.name


# --- the parser -------------------------------------------------------------------------------
frames_st = st.lists(
    st.tuples(
        st.sampled_from(
            [protocol.MODE_WRITE, protocol.MODE_WRITE_PDF, protocol.MODE_READ, protocol.MODE_REPLY]
        ),
        st.integers(0, 255),
        st.binary(min_size=0, max_size=40),
    ),
    min_size=1,
    max_size=6,
)


def _feed_in_chunks(parser: FrameParser, data: bytes, cuts) -> list:
    out = []
    points = sorted({c % (len(data) + 1) for c in cuts}) + [len(data)]
    start = 0
    for point in points:
        out += parser.feed(data[start:point])
        start = point
    return out


@given(noise=st.binary(max_size=400), cuts=st.lists(st.integers(0, 10_000), max_size=8))
@settings(max_examples=300)
def test_random_bytes_never_raise_and_yield_only_present_frames(noise, cuts):
    parser = FrameParser()
    frames = _feed_in_chunks(parser, noise, cuts) + parser.flush()
    for frame in frames:  # anything accepted must be an intact frame of the input
        assert protocol.encode_frame(*frame) in noise


@given(
    frames=frames_st,
    noise=st.lists(st.binary(max_size=30), min_size=7, max_size=7),
    cuts=st.lists(st.integers(0, 10_000), max_size=10),
)
@settings(max_examples=300)
def test_every_intact_frame_after_noise_is_recovered(frames, noise, cuts):
    stream = b""
    for i, frame in enumerate(frames):
        stream += noise[i] + protocol.encode_frame(*frame)
    stream += noise[-1]
    parser = FrameParser()
    got = _feed_in_chunks(parser, stream, cuts) + parser.flush()
    assert got == [Frame(*f) for f in frames]


mutation_st = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 10_000), st.integers(1, 255)),
    st.tuples(st.just("delete"), st.integers(0, 10_000), st.just(0)),
    st.tuples(st.just("insert"), st.integers(0, 10_000), st.integers(0, 255)),
    st.tuples(st.just("truncate"), st.integers(0, 10_000), st.just(0)),
)


def _mutate(frame: bytes, mutation) -> bytes:
    kind, pos, value = mutation
    i = pos % len(frame)
    if kind == "flip":
        return frame[:i] + bytes([(frame[i] + value) % 256]) + frame[i + 1 :]
    if kind == "delete":
        return frame[:i] + frame[i + 1 :]
    if kind == "insert":
        return frame[:i] + bytes([value]) + frame[i:]
    return frame[: max(1, i)]


@given(bad=frames_st, good=frames_st, mutation=mutation_st, cuts=st.lists(st.integers(0, 9999)))
@settings(max_examples=400)
def test_a_mutated_frame_is_dropped_and_the_next_ones_recovered(bad, good, mutation, cuts):
    corrupted = _mutate(protocol.encode_frame(*bad[0]), mutation)
    stream = corrupted + b"".join(protocol.encode_frame(*f) for f in good)
    parser = FrameParser()
    got = _feed_in_chunks(parser, stream, cuts) + parser.flush()
    intact = [Frame(*f) for f in good]
    if len(got) == len(intact) + 1:
        # only when the mutation left a valid frame (a byte inserted before the header or
        # after the tail): it must then be really there, byte for byte
        assert protocol.encode_frame(*got[0]) in corrupted
        got = got[1:]
    assert got == intact
    assert parser.stats.dropped + parser.stats.noise_bytes > 0


def test_a_header_inside_data_is_not_taken_for_a_frame():
    inner = protocol.encode_write(0x40, b"\x01")  # a whole valid frame inside the data
    outer = protocol.encode_write(0x13, b"\x55\x00" + inner + b"\x55")
    parser = FrameParser()
    assert parser.feed(outer) == [Frame(protocol.MODE_WRITE, 0x13, b"\x55\x00" + inner + b"\x55")]
    # after a truncated frame the parser rescans byte by byte: the outer frame still wins
    # over the header inside its data, because it starts first
    truncated = protocol.encode_reply(0x50, b"\x80" * 12)[:9]
    got = FrameParser().feed(truncated + outer + protocol.encode_read(1, 1))
    assert Frame(protocol.MODE_WRITE, 0x13, b"\x55\x00" + inner + b"\x55") in got
    assert got[-1] == Frame(protocol.MODE_READ, 1, b"\x01")


def test_drop_counters():
    good = protocol.encode_read(1, 1)
    bad_chk = good[:6] + bytes([good[6] ^ 1]) + good[7:]
    bad_tail = good[:-1] + b"\xab"
    parser = FrameParser()
    assert parser.feed(b"\x01\x02\x03" + bad_chk + bad_tail + good) == [Frame(2, 1, b"\x01")]
    assert parser.stats.bad_checksum == 1
    assert parser.stats.bad_tail == 1
    assert parser.stats.noise_bytes >= 3
    assert parser.stats.frames == 1
    short = FrameParser(max_frame_len=20)
    assert short.feed(b"\x55\x00\x30" + good) == [Frame(2, 1, b"\x01")]
    assert short.stats.bad_length == 1


def test_resync_releases_a_frame_behind_a_corrupted_length():
    good = protocol.encode_reply(1, b"\x50")
    parser = FrameParser()
    assert parser.feed(b"\x55\x00\xff\x12\x01" + good) == []  # waits for 255 bytes
    assert parser.pending > 0
    assert parser.resync() == [Frame(protocol.MODE_REPLY, 1, b"\x50")]
