"""rFLEX framing: a sans-IO encoder and a streaming decoder (``../shared/specs/rflex.md``).

Facts relied on (spec, "Frame" and "Byte stuffing")::

    1B 02 | PORT | ID | OPCODE | LEN | DATA[LEN] | CHK | 1B 03
    CHK   = XOR of PORT, ID, OPCODE, LEN and every DATA byte
    stuffing inside PORT..CHK:  1B -> 1B 00      7C -> 7C 1B 01

A receiver un-stuffs: after a ``1B``, ``00`` is a literal ``1B``, ``01`` deletes the ``1B 01`` pair,
``03`` ends the frame and ``02`` starts a new one (the frame in progress is abandoned). The base always
stuffs what it sends; whether it insists on stuffed input is unconfirmed, so :func:`encode_frame` takes
``stuff`` (default on). The decoder also accepts unstuffed frames as long as they contain no ``1B``.

The decoder never trusts LEN to find the end of a frame: it scans for the end marker, then checks LEN
against the number of bytes actually received and the XOR. A frame that fails any check, is abandoned
by a new start marker, exceeds the largest possible frame without an end marker, or holds an escape other
than ``00 01 02 03`` is dropped, counted in :class:`DecoderStats`, and the decoder hunts for the next
``1B 02``. Nothing here does I/O or blocks.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from drivers.errors import ProtocolError

START = b"\x1b\x02"
END = b"\x1b\x03"
ESC = 0x1B
_ESC_B = b"\x1b"
_PIPE_B = b"\x7c"

MAX_DATA_LEN = 255
# PORT, ID, OPCODE, LEN, DATA, CHK: the most un-stuffed bytes a frame can hold between its markers.
MAX_BODY_LEN = MAX_DATA_LEN + 5

# Below this size a plain loop computes the XOR fastest; above it, folding one big int wins.
_XOR_LOOP_MAX = 48


class Port(IntEnum):
    """rFLEX ports (the first header byte)."""

    SYS = 1
    MOT = 2
    JSTK = 3
    SONAR = 4
    DIO = 5
    IR = 6


@dataclass(frozen=True, slots=True)
class Frame:
    """One un-stuffed rFLEX frame. ``data`` is at most 255 bytes; ``port``, ``opcode`` and ``id`` are bytes."""

    port: int
    opcode: int
    data: bytes = b""
    id: int = 0


def xor_checksum(data: bytes) -> int:
    """XOR of every byte of ``data`` (0 for empty input)."""
    n = len(data)
    if n <= _XOR_LOOP_MAX:
        x = 0
        for c in data:
            x ^= c
        return x
    # Fold the bytes as one integer: each step XORs the top half onto the bottom half.
    width = 1
    while width < n:
        width *= 2
    v = int.from_bytes(data, "little")
    bits = width * 8
    while bits > 8:
        bits //= 2
        v = (v >> bits) ^ (v & ((1 << bits) - 1))
    return v


def encode_frame(frame: Frame, *, stuff: bool = True) -> bytes:
    """The bytes of ``frame`` on the wire, with byte stuffing unless ``stuff`` is false.

    Raises :class:`ProtocolError` if a header field is not a byte or the data is longer than 255 bytes.
    """
    n = len(frame.data)
    if n > MAX_DATA_LEN:
        raise ProtocolError(f"rFLEX frame data is {n} bytes; at most {MAX_DATA_LEN} fit (port {frame.port})")
    for name, value in (("port", frame.port), ("id", frame.id), ("opcode", frame.opcode)):
        if not 0 <= value <= 0xFF:
            raise ProtocolError(f"rFLEX frame {name} must be 0..255, got {value!r}")
    body = bytes((frame.port, frame.id, frame.opcode, n)) + frame.data
    body += bytes((xor_checksum(body),))
    if stuff:
        # Order matters: 1B first, so the 1B inserted after each 7C is not escaped again.
        body = body.replace(_ESC_B, b"\x1b\x00").replace(_PIPE_B, b"\x7c\x1b\x01")
    return START + body + END


@dataclass
class DecoderStats:
    """Counters of a :class:`FrameDecoder` (they only grow).

    ``bytes_discarded`` counts stream bytes that did not end up in a good frame: garbage between frames
    and the bytes of every dropped frame.
    """

    frames_ok: int = 0
    bad_checksum: int = 0
    bad_length: int = 0
    missing_end: int = 0
    bytes_discarded: int = 0
    bad_escape: int = 0  # 1B followed by a byte other than 00/01/02/03 (an extension of the agreed fields)

    @property
    def bad_frames(self) -> int:
        """Frames that were started and dropped, for whatever reason."""
        return self.bad_checksum + self.bad_length + self.missing_end + self.bad_escape


class FrameDecoder:
    """Streaming rFLEX decoder: feed any chunks of the byte stream, get the complete good frames.

    The result does not depend on how the stream is split. Bytes of an unfinished frame are kept for
    the next :meth:`feed` (at most one frame's worth, so memory stays bounded).
    """

    def __init__(self) -> None:
        self.stats = DecoderStats()
        self._pending = b""

    def feed(self, data: bytes) -> list[Frame]:
        """Add ``data`` to the stream; return the frames it completed, in order."""
        buf = self._pending + bytes(data) if self._pending else bytes(data)
        out: list[Frame] = []
        stats = self.stats
        n = len(buf)
        i = 0  # everything before i is consumed (decoded or discarded)
        while True:
            s = buf.find(START, i)
            if s < 0:
                # Keep a trailing 1B: it may be the first half of a start marker.
                keep = n - 1 if n > i and buf[n - 1] == ESC else n
                stats.bytes_discarded += keep - i
                self._pending = buf[keep:]
                return out
            stats.bytes_discarded += s - i
            # Scan the frame body from after the start marker, un-stuffing as we go.
            p = s + 2
            parts: list[bytes] = []
            body_len = 0
            while True:
                j = buf.find(_ESC_B, p)
                if j < 0 or j + 1 >= n:
                    stop = n if j < 0 else j
                    if body_len + (stop - p) > MAX_BODY_LEN:
                        # No end marker where one must have been: drop and hunt after the start marker.
                        stats.missing_end += 1
                        stats.bytes_discarded += 2
                        i = s + 2
                        break
                    # Incomplete frame: wait for more bytes.
                    self._pending = buf[s:]
                    return out
                seg = buf[p:j]
                body_len += len(seg)
                if body_len > MAX_BODY_LEN:
                    stats.missing_end += 1
                    stats.bytes_discarded += 2
                    i = s + 2
                    break
                code = buf[j + 1]
                if code == 0x00:  # literal 1B
                    parts.append(seg)
                    parts.append(_ESC_B)
                    body_len += 1
                    p = j + 2
                elif code == 0x01:  # "7C 1B 01" reads as "7C": the 7C is already in seg
                    parts.append(seg)
                    p = j + 2
                elif code == 0x03:  # end of frame
                    end = j + 2
                    if parts:
                        parts.append(seg)
                        body = b"".join(parts)
                    else:
                        body = seg  # the common case: nothing was stuffed
                    # Inline checks (hot path): LEN against what arrived, then the XOR of everything.
                    blen = len(body)
                    if blen < 5 or body[3] != blen - 5:
                        stats.bad_length += 1
                        stats.bytes_discarded += end - s
                    else:
                        x = 0
                        if blen <= _XOR_LOOP_MAX:
                            for c in body:
                                x ^= c
                        else:
                            x = xor_checksum(body)
                        if x:
                            stats.bad_checksum += 1
                            stats.bytes_discarded += end - s
                        else:
                            stats.frames_ok += 1
                            out.append(Frame(body[0], body[2], body[4:-1], body[1]))
                    i = end
                    break
                elif code == 0x02:  # a new frame starts: this one lost its end
                    stats.missing_end += 1
                    stats.bytes_discarded += j - s
                    i = j
                    break
                else:
                    stats.bad_escape += 1
                    stats.bytes_discarded += j + 1 - s
                    i = j + 1
                    break

    @property
    def pending_bytes(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._pending)
