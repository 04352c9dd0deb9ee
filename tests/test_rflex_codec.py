"""rFLEX framing: the spec's worked frames byte-exact, and hypothesis properties of the streaming decoder."""

from __future__ import annotations

import random

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from drivers.errors import ProtocolError
from drivers.rflex.codec import END, START, Frame, FrameDecoder, Port, encode_frame, xor_checksum

frames_st = st.builds(
    Frame,
    port=st.integers(0, 255),
    opcode=st.integers(0, 255),
    data=st.binary(max_size=255),
    id=st.integers(0, 255),
)
# Data biased towards the bytes that matter to stuffing.
special_bytes = st.sampled_from([0x1B, 0x7C, 0x00, 0x01, 0x02, 0x03, 0xFF])
tricky_frames_st = st.builds(
    Frame,
    port=st.one_of(special_bytes, st.integers(0, 255)),
    opcode=st.one_of(special_bytes, st.integers(0, 255)),
    data=st.lists(st.one_of(special_bytes, st.integers(0, 255)), max_size=60).map(bytes),
    id=st.one_of(special_bytes, st.integers(0, 255)),
)
any_frames_st = st.one_of(frames_st, tricky_frames_st)


SENTINEL = Frame(Port.SYS, 1, b"end")


def decode_all(stream: bytes) -> tuple[list[Frame], FrameDecoder]:
    dec = FrameDecoder()
    return dec.feed(stream), dec


# --- the spec's worked frames ---------------------------------------------------------------------------

WORKED = [
    (Frame(Port.SYS, 1), "1B 02 01 00 01 00 00 1B 03"),
    (Frame(Port.MOT, 34, bytes.fromhex("000186A000000003")), "1B 02 02 00 22 08 00 01 86 A0 00 00 00 03 0C 1B 03"),
    (Frame(Port.DIO, 0, bytes.fromhex("000186A0")), "1B 02 05 00 00 04 00 01 86 A0 26 1B 03"),
    (Frame(Port.MOT, 10), "1B 02 02 00 0A 00 08 1B 03"),
    (Frame(Port.MOT, 11), "1B 02 02 00 0B 00 09 1B 03"),
    (Frame(Port.MOT, 12), "1B 02 02 00 0C 00 0E 1B 03"),
    (
        Frame(Port.SONAR, 0, bytes.fromhex("00007530000000000000000002"), id=4),
        "1B 02 04 04 00 0D 00 00 75 30 00 00 00 00 00 00 00 00 02 4A 1B 03",
    ),
]


@pytest.mark.parametrize(("frame", "wire"), WORKED)
def test_worked_frames_byte_exact(frame: Frame, wire: str) -> None:
    expected = bytes.fromhex(wire)
    assert encode_frame(frame) == expected
    assert encode_frame(frame, stuff=False) == expected
    out, dec = decode_all(expected)
    assert out == [frame]
    assert dec.stats.frames_ok == 1 and dec.stats.bad_frames == 0


def test_stuffing_of_1b_and_7c() -> None:
    frame = Frame(Port.MOT, 7, bytes([0x1B, 0x7C, 0x41]))
    body = bytes([2, 0, 7, 3, 0x1B, 0x7C, 0x41])
    chk = xor_checksum(body)
    assert encode_frame(frame) == START + bytes([2, 0, 7, 3, 0x1B, 0x00, 0x7C, 0x1B, 0x01, 0x41, chk]) + END
    assert encode_frame(frame, stuff=False) == START + body + bytes([chk]) + END


def test_encode_rejects_what_does_not_fit() -> None:
    with pytest.raises(ProtocolError, match="255"):
        encode_frame(Frame(1, 1, bytes(256)))
    with pytest.raises(ProtocolError, match="port"):
        encode_frame(Frame(256, 1))


def test_xor_checksum_long_and_short() -> None:
    rng = random.Random(3)
    for n in (0, 1, 47, 48, 49, 64, 200, 260):
        data = bytes(rng.randrange(256) for _ in range(n))
        x = 0
        for c in data:
            x ^= c
        assert xor_checksum(data) == x


# --- properties -------------------------------------------------------------------------------------------


@given(any_frames_st)
def test_round_trip_stuffed(frame: Frame) -> None:
    wire = encode_frame(frame)
    # Stuffing leaves exactly two start/end markers: the frame's own.
    assert wire.count(START) == 1 and wire.count(END) == 1
    out, dec = decode_all(wire)
    assert out == [frame]
    assert dec.stats.bytes_discarded == 0


@given(any_frames_st)
def test_round_trip_unstuffed_without_1b(frame: Frame) -> None:
    wire = encode_frame(frame, stuff=False)
    assume(0x1B not in wire[2:-2])
    out, _ = decode_all(wire)
    assert out == [frame]


@given(st.lists(any_frames_st, min_size=1, max_size=8), st.lists(st.integers(0, 10_000), max_size=12))
def test_any_split_of_the_stream(frames: list[Frame], cuts: list[int]) -> None:
    stream = b"".join(encode_frame(f) for f in frames)
    points = sorted({c % (len(stream) + 1) for c in cuts})
    dec = FrameDecoder()
    out: list[Frame] = []
    prev = 0
    for p in [*points, len(stream)]:
        out.extend(dec.feed(stream[prev:p]))
        prev = p
    assert out == frames
    assert dec.stats.frames_ok == len(frames) and dec.stats.bad_frames == 0
    assert dec.pending_bytes == 0


@settings(max_examples=30)
@given(st.lists(any_frames_st, min_size=1, max_size=3))
def test_byte_at_a_time(frames: list[Frame]) -> None:
    stream = b"".join(encode_frame(f) for f in frames)
    dec = FrameDecoder()
    out = [f for b in stream for f in dec.feed(bytes([b]))]
    assert out == frames


garbage_st = st.one_of(
    st.binary(max_size=40),
    st.lists(st.sampled_from([0x1B, 0x02, 0x00, 0x01, 0x03, 0x7C, 0xAA]), max_size=40).map(bytes),
)


@given(st.lists(st.tuples(garbage_st, any_frames_st), min_size=1, max_size=6))
def test_garbage_between_frames(pairs: list[tuple[bytes, Frame]]) -> None:
    # Garbage holding an end marker could, by XOR-collision chance, complete a junk frame; excluded here.
    garbage = [g for g, _ in pairs]
    assume(all(END not in g for g in garbage))
    frames = [f for _, f in pairs]
    stream = b"".join(g + encode_frame(f) for g, f in pairs)
    out, dec = decode_all(stream)
    assert out == frames
    assert dec.stats.frames_ok == len(frames)
    # Every garbage byte, and nothing else, was discarded.
    assert dec.stats.bytes_discarded == sum(map(len, garbage))


@given(
    st.lists(any_frames_st, min_size=3, max_size=5),
    st.data(),
)
def test_flipped_bit_never_yields_a_wrong_frame_silently(frames: list[Frame], data: st.DataObject) -> None:
    """A single flipped bit in frame k loses (at most) frame k, always counted; every other frame arrives.

    A wrong frame can only appear when the flip forges a start or end marker inside frame k, making a
    shorter junk frame whose LEN and XOR happen to match (probability ~2^-16): that case is allowed and
    nothing else.
    """
    k = data.draw(st.integers(0, len(frames) - 1))
    wires = [encode_frame(f) for f in frames]
    bit = data.draw(st.integers(0, 8 * len(wires[k]) - 1))
    bad = bytearray(wires[k])
    bad[bit // 8] ^= 1 << (bit % 8)
    # A good frame closes the stream, so a damaged last frame cannot simply sit waiting for its end.
    stream = b"".join(wires[:k]) + bytes(bad) + b"".join(wires[k + 1 :]) + encode_frame(SENTINEL)
    out, dec = decode_all(stream)
    frames = [*frames, SENTINEL]
    others = frames[:k] + frames[k + 1 :]
    wrong = [f for f in out if f not in frames]
    assert [f for f in out if f in others] == others
    assert frames[k] not in out or frames.count(frames[k]) > 1
    assert dec.stats.bad_frames + dec.stats.bytes_discarded > 0
    if wrong:
        forged = bytes(bad).count(START) > 1 or bytes(bad).count(END) > 1
        assert forged and len(wrong) == 1


def test_flip_counts_over_every_bit_of_realistic_frames() -> None:
    """Exhaustive single-bit flips over a realistic stream: each flip is counted, no wrong frame appears.

    (Expected wrong frames: ~n_flips * 2^-16 with the marker-forging cases; for this fixed stream, none.)
    """
    rng = random.Random(7)
    frames = [Frame(Port.MOT, 33, bytes(rng.randrange(256) for _ in range(25)), id=i % 256) for i in range(12)]
    frames += [Frame(Port.SONAR, 2, bytes(rng.randrange(256) for _ in range(14))) for _ in range(4)]
    frames += [Frame(Port.SYS, 1, bytes([0x1B, 0x7C] * 4 + [0x1B]))]
    wires = [encode_frame(f) for f in frames]
    frames.append(SENTINEL)
    wires.append(encode_frame(SENTINEL))
    n_flips = lost = wrong = 0
    for k, w in enumerate(wires[:-1]):
        for bit in range(8 * len(w)):
            bad = bytearray(w)
            bad[bit // 8] ^= 1 << (bit % 8)
            before, after = b"".join(wires[:k]), b"".join(wires[k + 1 :])
            out, dec = decode_all(before + bytes(bad) + after)
            n_flips += 1
            wrong += sum(1 for f in out if f not in frames)
            if len([f for f in out if f in frames]) == len(frames) - 1:
                lost += 1
                assert dec.stats.bad_frames + dec.stats.bytes_discarded > 0
    assert n_flips > 4000
    assert lost == n_flips  # every single flip loses exactly its frame ...
    assert wrong == 0  # ... and never delivers a wrong one


def test_random_byte_corruption_counts() -> None:
    """1% of bytes replaced at random: good frames survive, damaged ones are counted, wrong ones are rare."""
    rng = random.Random(11)
    frames = [Frame(Port.MOT, 33, bytes(rng.randrange(256) for _ in range(25)), id=i % 256) for i in range(2000)]
    stream = bytearray(b"".join(encode_frame(f) for f in frames))
    hits_per_frame: dict[int, int] = {}
    offset = 0
    spans = []
    for f in frames:
        n = len(encode_frame(f))
        spans.append((offset, offset + n))
        offset += n
    hit = sorted(rng.sample(range(len(stream)), len(stream) // 100))
    for pos in hit:
        new = rng.randrange(256)
        if new != stream[pos]:
            stream[pos] = new
            i = next(i for i, (a, b) in enumerate(spans) if a <= pos < b)
            hits_per_frame[i] = hits_per_frame.get(i, 0) + 1
    damaged = set(hits_per_frame)
    multi_hit = sum(1 for n in hits_per_frame.values() if n > 1)
    out, dec = decode_all(bytes(stream) + encode_frame(SENTINEL))
    out.remove(SENTINEL)
    wanted = set(frames)
    wrong = sum(1 for f in out if f not in wanted)
    # Two damaged bytes in one frame with equal XOR deltas pass the checksum (probability 1/256 per such
    # frame): the XOR-collision floor of the protocol. Single hits never pass.
    assert multi_hit > 50
    assert wrong <= max(2, multi_hit // 32)
    intact = [f for i, f in enumerate(frames) if i not in damaged]
    # Resync happens at the next start marker, so damage never spreads to an undamaged frame.
    assert [f for f in out if f in intact] == intact
    assert dec.stats.frames_ok == len(out) + 1
    assert dec.stats.bad_frames >= len(damaged) // 2
    assert dec.stats.bad_frames <= 2 * len(damaged)  # a forged start marker splits one frame in two


def test_every_byte_value_inside_data() -> None:
    for v in range(256):
        frame = Frame(Port.IR, 1, bytes([v]) * 3 + bytes([v ^ 0x1B, v ^ 0x7C]), id=v)
        out, _ = decode_all(encode_frame(frame))
        assert out == [frame]
    whole = Frame(Port.IR, 1, bytes(range(255)))
    also = Frame(Port.IR, 1, bytes(range(1, 256)))
    out, _ = decode_all(encode_frame(whole) + encode_frame(also))
    assert out == [whole, also]


def test_missing_end_is_bounded_and_resyncs() -> None:
    good = Frame(Port.SYS, 1, b"abc")
    stream = START + bytes([0x41]) * 400 + encode_frame(good)
    out, dec = decode_all(stream)
    assert out == [good]
    assert dec.stats.missing_end == 1
    assert dec.stats.bytes_discarded == 402


def test_new_start_abandons_frame_in_progress() -> None:
    good = Frame(Port.SYS, 1, b"xyz")
    truncated = encode_frame(Frame(Port.MOT, 33, bytes(25)))[:-2]
    out, dec = decode_all(truncated + encode_frame(good))
    assert out == [good]
    assert dec.stats.missing_end == 1
    assert dec.stats.bytes_discarded == len(truncated)


def test_bad_checksum_bad_length_bad_escape_are_counted() -> None:
    good = Frame(Port.SYS, 1)
    wire = bytearray(encode_frame(Frame(Port.MOT, 10, b"\x05\x06")))
    wire[-3] ^= 0x40  # the checksum
    short = START + bytes([2, 0, 10, 5, 1, 2]) + bytes([2 ^ 10 ^ 5 ^ 1 ^ 2]) + END
    escape = START + bytes([1, 0, 1, 0x1B, 0x55, 0]) + END
    out, dec = decode_all(bytes(wire) + encode_frame(good) + short + encode_frame(good) + escape + encode_frame(good))
    assert out == [good, good, good]
    assert (dec.stats.bad_checksum, dec.stats.bad_length, dec.stats.bad_escape) == (1, 1, 1)
    assert dec.stats.bad_frames == 3


def test_partial_frame_waits_and_trailing_escape_is_kept() -> None:
    frame = Frame(Port.MOT, 33, bytes(range(25)))
    wire = encode_frame(frame)
    dec = FrameDecoder()
    assert dec.feed(b"\x99\x1b") == []
    assert dec.pending_bytes == 1
    assert dec.feed(wire[1:10]) == []  # completes the start marker with the 1B kept from before
    assert dec.feed(wire[10:]) == [frame]
    assert dec.stats.bytes_discarded == 1
