"""The ZeroMQ wire format, the publisher (single frames, rate limits, no blocking) and the tap client."""

from __future__ import annotations

import argparse
import asyncio
import json
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zmq
import zmq.asyncio
from hypothesis import given
from hypothesis import strategies as st
from zmqtools import arun, subscribe

from b14d.commands.tap import format_message, jsonable
from b14d.commands.tap import run as tap_run
from b14d.publisher import Publisher
from b14d.wire import (
    SCHEMA_VERSION,
    TopicEncoder,
    WireError,
    decode,
    encode,
    payload_for,
    topic_prefix,
)
from drivers.clock import ScaledClock
from drivers.types import BumpState, IrScan, Odometry, SonarScan, VisualSonar


def test_frame_layout_is_topic_space_msgpack() -> None:
    frame = encode("odom", {"x_m": 1.5}, seq=7, stamp_s=2.25)
    topic, _, body = frame.partition(b" ")
    assert topic == b"odom"
    # A plain msgpack client decodes it with no help from b14d.
    assert msgpack.unpackb(body) == {"v": SCHEMA_VERSION, "seq": 7, "stamp_s": 2.25, "x_m": 1.5}
    msg = decode(frame)
    assert (msg.topic, msg.seq, msg.stamp_s, msg.body["x_m"]) == ("odom", 7, 2.25, 1.5)


def test_reserved_keys_and_bad_topics_refused() -> None:
    with pytest.raises(WireError, match="reserved"):
        encode("odom", {"seq": 1}, seq=0, stamp_s=0.0)
    for topic in ("", "a b", "tést"):
        with pytest.raises(WireError, match="bad topic"):
            encode(topic, {}, seq=0, stamp_s=0.0)
    with pytest.raises(WireError):
        encode("odom", {"x": object()}, seq=0, stamp_s=0.0)
    assert topic_prefix("odom") == b"odom "


@pytest.mark.parametrize(
    ("frame", "fragment"),
    [
        (b"odom", "prefix"),
        (b" \x80", "prefix"),
        (b"odom \xc1", "msgpack"),
        (b"odom " + msgpack.packb([1, 2]), "not a map"),
        (b"odom " + msgpack.packb({"v": 1, "seq": 0}), "stamp_s"),
        (b"odom " + msgpack.packb({"v": 2, "seq": 0, "stamp_s": 0.0}), "schema version"),
        (b"odom " + msgpack.packb({"v": 1, "seq": 0, "stamp_s": 0.0}) + b"\x00", "msgpack"),
    ],
)
def test_decode_rejects_malformed(frame: bytes, fragment: str) -> None:
    with pytest.raises(WireError, match=fragment):
        decode(frame)


@given(st.dictionaries(st.text(min_size=1, max_size=8).filter(lambda k: k not in {"v", "seq", "stamp_s"}),
                       st.one_of(st.integers(-2**63, 2**63 - 1), st.floats(allow_nan=False), st.text(max_size=20),
                                 st.binary(max_size=20), st.lists(st.floats(allow_nan=False), max_size=16)),
                       max_size=6),
       st.integers(0, 2**32), st.floats(0, 1e9))
def test_round_trip(payload: dict[str, object], seq: int, stamp_s: float) -> None:
    msg = decode(encode("sample", payload, seq=seq, stamp_s=stamp_s))
    assert msg.seq == seq and msg.stamp_s == stamp_s
    assert {k: v for k, v in msg.body.items() if k not in {"v", "seq", "stamp_s"}} == payload


def test_per_topic_sequence_numbers() -> None:
    enc = TopicEncoder()
    seqs = [decode(enc.encode(t, {}, 0.0)).seq for t in ("odom", "odom", "sonar", "odom", "sonar")]
    assert seqs == [0, 1, 0, 2, 1]


def test_payloads_from_driver_values() -> None:
    odom = Odometry(1.0, 0.5, -0.25, 0.1, 0.2, -0.3)
    topic, payload, stamp = payload_for(odom)  # type: ignore[misc]
    assert (topic, stamp) == ("odom", 1.0)
    assert payload == {"x_m": 0.5, "y_m": -0.25, "theta_rad": 0.1, "v_mps": 0.2, "w_radps": -0.3}
    ranges = np.full(16, 2.0)
    ranges[3] = np.inf
    scan = SonarScan(2.0, ranges, np.zeros(16), 6.0)
    sonar = payload_for(scan)
    assert sonar is not None and sonar[0] == "sonar"
    assert len(sonar[1]["ranges_m"]) == 16 and sonar[1]["ranges_m"][3] == 6.0  # no echo = the maximum
    assert all(type(x) is float for x in sonar[1]["ranges_m"])
    ir = payload_for(IrScan(3.0, np.arange(16, dtype=np.int64)))
    assert ir is not None and ir[1]["values"] == list(range(16))
    bump = payload_for(BumpState(4.0, (False, True)))
    assert bump is not None and bump[1] == {"panels": [False, True], "any": True}
    vs = payload_for(VisualSonar(5.0, np.linspace(0, 1, 8), np.ones(8)))
    assert vs is not None and vs[0] == "vsonar" and len(vs[1]["heights"]) == 8
    assert payload_for("something else") is None
    for _, p, s in (sonar, ir, bump, vs):
        decode(encode("x", p, seq=0, stamp_s=s))  # all plain msgpack types


def test_tap_formats_json_lines() -> None:
    frame = encode("grid", {"data": b"\x01\x02\x03", "nan": float("nan"), "nested": {"b": b"xy"}}, seq=3, stamp_s=1.0)
    line = json.loads(format_message(frame))
    assert line["topic"] == "grid" and line["seq"] == 3 and line["v"] == 1
    assert line["data"] == {"bytes": 3} and line["nested"]["b"] == {"bytes": 2} and line["nan"] is None
    assert json.loads(format_message(frame, b64=True))["data"] == "AQID"
    assert jsonable([b"", 1]) == [{"bytes": 0}, 1]


async def _wait_connected(pub: Publisher, sub: zmq.asyncio.Socket, topic: str) -> None:
    """PUB/SUB joins late: publish probes until one arrives (then drain)."""
    for _ in range(200):
        pub.publish(topic, {"probe": True})
        if await sub.poll(20):
            while await sub.poll(50):
                await sub.recv()
            return
    raise AssertionError("subscriber never connected")


@arun
async def test_publisher_sends_single_frames(tmp_path: Path) -> None:
    ctx = zmq.asyncio.Context()
    clock = ScaledClock(1.0)
    pub = Publisher(ctx, f"ipc://{tmp_path}/pub", clock)
    endpoint = pub.bind()
    sub = await subscribe(ctx, endpoint, "odom")
    try:
        await _wait_connected(pub, sub, "odom")
        pub.publish("odom", {"x_m": 1.0}, stamp_s=12.5)
        pub.publish("sonar", {"ranges_m": [1.0] * 16})  # not subscribed: filtered by prefix
        frames = await asyncio.wait_for(sub.recv_multipart(), 2.0)
        assert len(frames) == 1
        msg = decode(frames[0])
        assert msg.topic == "odom" and msg.body["x_m"] == 1.0 and msg.stamp_s == 12.5
        assert not await sub.poll(100)
    finally:
        sub.close(linger=0)
        pub.close()
        pub.close()  # idempotent
        ctx.destroy(linger=0)


@pytest.mark.parametrize("burst", [1, 2])
@arun
async def test_rate_limit_latest_wins(tmp_path: Path, burst: int) -> None:
    ctx = zmq.asyncio.Context()
    clock = ScaledClock(1.0)
    pub = Publisher(ctx, "tcp://127.0.0.1:0", clock, rates_hz={"odom": 5.0}, burst=burst)
    endpoint = pub.bind()
    assert not endpoint.endswith(":0")
    sub = await subscribe(ctx, endpoint, "odom")
    runner = asyncio.create_task(pub.run(), name="publish")
    try:
        await _wait_connected(pub, sub, "odom")
        await asyncio.sleep(0.3 + burst / 5.0)  # the bucket refills meanwhile (a pending probe is flushed)
        while await sub.poll(50):
            await sub.recv()
        await asyncio.sleep(burst / 5.0 + 0.05)
        first = pub.next_seq("odom")
        coalesced0 = pub.coalesced
        for i in range(10):
            pub.publish("odom", {"i": i})
        got = []
        while len(got) < burst + 1:
            got.append(decode(await asyncio.wait_for(sub.recv(), 2.0)))
        # The burst: `burst` messages at once, then the newest one when a token is due; nothing else.
        assert [m.body["i"] for m in got] == [*range(burst), 9]
        assert [m.seq for m in got] == list(range(first, first + burst + 1))
        assert pub.coalesced - coalesced0 == 10 - burst - 1  # the first held one is not "coalesced"
        assert not await sub.poll(400)
    finally:
        runner.cancel()
        with pytest.raises(asyncio.CancelledError):
            await runner
        sub.close(linger=0)
        pub.close()
        ctx.destroy(linger=0)


@arun
async def test_publish_without_subscribers_or_after_close_never_blocks() -> None:
    ctx = zmq.asyncio.Context()
    pub = Publisher(ctx, "inproc://nobody", ScaledClock(1.0), sndhwm=1)
    pub.bind()
    for _ in range(5000):
        pub.publish("odom", {"x": 1})
    pub.close()
    pub.publish("odom", {"x": 1})
    assert pub.dropped >= 1
    ctx.destroy(linger=0)


def test_tap_cli_prints_and_counts(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import threading

    ctx = zmq.Context()
    pub_sock = ctx.socket(zmq.PUB)
    pub_sock.setsockopt(zmq.LINGER, 0)
    endpoint = f"ipc://{tmp_path}/tap"
    pub_sock.bind(endpoint)
    stop = threading.Event()

    def feed() -> None:
        seq = 0
        while not stop.is_set():
            pub_sock.send(encode("status", {"state": "running"}, seq=seq, stamp_s=0.0))
            pub_sock.send(encode("odom", {"x_m": 0.0}, seq=seq, stamp_s=0.0))
            pub_sock.send(b"garbage")
            seq += 1
            stop.wait(0.01)

    feeder = threading.Thread(target=feed, name="feeder")
    feeder.start()
    try:
        args = argparse.Namespace(topics=["status"], connect=endpoint, count=3, timeout=5.0, base64=False)
        assert tap_run(args) == 0
    finally:
        stop.set()
        feeder.join()
        pub_sock.close()
        ctx.destroy(linger=0)
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(lines) == 3 and all(x["topic"] == "status" and x["state"] == "running" for x in lines)


def test_tap_cli_timeout_and_bad_endpoint(tmp_path: Path) -> None:
    args = argparse.Namespace(topics=["odom"], connect=f"ipc://{tmp_path}/none", count=1, timeout=0.3, base64=False)
    assert tap_run(args) == 1
    args = argparse.Namespace(topics=["odom"], connect="nonsense", count=1, timeout=0.3, base64=False)
    assert tap_run(args) == 2


def test_conflating_subscriber_gets_the_newest_whole_message(tmp_path: Path) -> None:
    """Single frames are what makes ZMQ_CONFLATE usable: a latest-only client gets one complete message."""
    import time

    ctx = zmq.Context()
    pub = Publisher(ctx, f"ipc://{tmp_path}/conflate", ScaledClock(1.0))
    endpoint = pub.bind()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.CONFLATE, 1)
    sub.setsockopt(zmq.SUBSCRIBE, topic_prefix("odom"))
    sub.connect(endpoint)
    try:
        for _ in range(200):  # PUB/SUB joins late: probe until one arrives
            pub.publish("odom", {"i": -1})
            if sub.poll(20):
                break
        sub.recv()
        for i in range(200):
            pub.publish("odom", {"i": i})
        time.sleep(0.3)
        msg = decode(sub.recv())
        assert msg.body["i"] == 199
        assert not sub.poll(100)
    finally:
        sub.close(linger=0)
        pub.close()
        ctx.destroy(linger=0)
