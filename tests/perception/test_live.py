"""``run --foxglove``: the live Foxglove WebSocket server on 127.0.0.1, read by a plain WebSocket
client (the ``websockets`` package): it advertises every output topic with the annotated MCAP's
ROS 2 schema, and what it sends is the MCAP's bytes; replay pacing; the missing extra named."""

from __future__ import annotations

import json
import socket
import struct
import sys
import threading
import time

import pytest

from learn2drive.perception.annotate import Messages
from learn2drive.perception.run import TOPICS, Output
from tests.badinput.harness import error_lines, run
from tests.perception import test_run

pytest.importorskip("foxglove")
client = pytest.importorskip("websockets.sync.client")
from websockets.exceptions import ConnectionClosed  # noqa: E402 - after the skip

bundle = test_run.bundle  # the speed-only bundle, as a fixture of this module too
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01  # the protocol's binary opcode of a message


def _advertised(ws) -> dict[str, dict]:
    """Read until the server's advertise message; its channels by topic."""
    channels: dict[str, dict] = {}
    while set(channels) != set(TOPICS):
        msg = ws.recv(timeout=10)
        if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
            channels.update({c["topic"]: c for c in json.loads(msg)["channels"]})
    return channels


def _subscribe(ws, channels: dict[str, dict]) -> dict[int, str]:
    """Subscribe to every channel; the topic of each subscription id."""
    subs = [{"id": k, "channelId": c["id"]} for k, c in enumerate(channels.values())]
    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
    return {k: topic for k, topic in enumerate(channels)}


def _data(msg) -> tuple[int, int, bytes] | None:
    """(subscription id, log time ns, payload) of a message-data frame, else None."""
    if not isinstance(msg, bytes) or msg[0] != MESSAGE_DATA:
        return None
    sub, ns = struct.unpack_from("<IQ", msg, 1)
    return sub, ns, msg[13:]


def test_the_server_advertises_the_mcap_schemas_and_sends_the_mcap_bytes():
    from learn2drive.perception.live import LiveServer

    msgs = Messages()
    with LiveServer(port=0) as server:
        assert server.port > 0 and server.url == f"ws://127.0.0.1:{server.port}"
        with client.connect(server.url, subprotocols=SUBPROTOCOLS) as ws:
            channels = _advertised(ws)
            for topic, msgtype in TOPICS.items():
                c = channels[topic]
                assert (c["encoding"], c["schemaName"], c["schemaEncoding"]) == (
                    "cdr",
                    msgtype,
                    "ros2msg",
                )
                assert c["schema"] == msgs.store.generate_msgdef(msgtype, ros_version=2)[0]
            out = Output(2.5, "/perception/speed/reactive", 7.25)
            topic_of = _subscribe(ws, {out.topic: channels[out.topic]})
            assert server.wait_for_client(10)
            server.publish(out, 2_500_000_000)
            got = None
            while got is None:
                got = _data(ws.recv(timeout=10))
            sub, ns, payload = got
            assert topic_of[sub] == out.topic and ns == 2_500_000_000
            assert payload == msgs.serialize(out, ns)


def test_the_live_server_binds_to_localhost_by_default():
    from learn2drive.cli import build_parser
    from learn2drive.perception import live

    args = build_parser().parse_args(["run", "b", "log.mcap", "--foxglove"])
    assert args.host == live.DEFAULT_HOST == "127.0.0.1" and args.port == live.DEFAULT_PORT
    with live.LiveServer(port=0) as server:
        assert f"ds.url=ws%3A%2F%2F127.0.0.1%3A{server.port}" in server.server.app_url()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_run_foxglove_serves_what_it_writes_to_the_mcap(bundle, tmp_path):
    from learn2drive.io.mcap_writer import write_mcap

    make_reader = pytest.importorskip("mcap.reader").make_reader
    log = write_mcap(test_run._drive(4.0), tmp_path / "log.mcap")
    out, port = tmp_path / "annotated.mcap", _free_port()
    argv = ["run", str(bundle), str(log), "-o", str(out), "--foxglove", "--port", str(port)]
    argv += ["--rate", "20", "--wait-client", "--start-time", "2026-06-01T12:00Z"]
    outcome = []
    thread = threading.Thread(target=lambda: outcome.append(run(argv)), daemon=True)
    thread.start()
    received: list[tuple[str, int, bytes]] = []
    deadline = time.monotonic() + 60
    while True:  # the server starts once the bundle and the log are read
        try:
            ws = client.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS)
            break
        except OSError:
            assert time.monotonic() < deadline and thread.is_alive(), outcome
            time.sleep(0.05)
    with ws:
        topic_of = _subscribe(ws, _advertised(ws))
        try:
            while True:
                got = _data(ws.recv(timeout=30))
                if got is not None:
                    received.append((topic_of[got[0]], got[1], got[2]))
        except ConnectionClosed:
            pass  # the replay ended and the server stopped
    thread.join(30)
    assert outcome and outcome[0].code == 0, outcome and outcome[0].describe()
    assert "serving on ws://127.0.0.1:" in outcome[0].stdout
    with open(out, "rb") as fh:
        written = {
            (ch.topic, m.log_time): m.data
            for _, ch, m in make_reader(fh).iter_messages()
            if ch.topic != "/diagnostics"  # its latency values are wall clock
        }
    live = [(t, ns, data) for t, ns, data in received if t != "/diagnostics"]
    assert {t for t, _, _ in received} >= {"/perception/shock", "/perception/speed/reactive"}
    assert len(live) > 0.9 * len(written)  # the server drops only when a client lags 1024 behind
    for topic, ns, data in live:
        assert written[(topic, ns)] == data, (topic, ns)
    assert min(ns for _, ns, _ in received) >= 1780315200 * 10**9


def test_paced_replays_at_the_rate():
    from learn2drive.perception.live import paced

    outs = [Output(t, "/perception/shock", 0.0) for t in (10.0, 10.1, 10.3)]
    start = time.monotonic()
    assert list(paced(outs, 2.0)) == outs
    assert time.monotonic() - start >= 0.15  # 0.3 s of log at twice real time
    start = time.monotonic()
    assert list(paced(outs * 100, 0)) == outs * 100
    assert time.monotonic() - start < 0.1


def test_without_the_sdk_the_error_names_the_extra(bundle, tmp_path, monkeypatch):
    from learn2drive.io.mcap_writer import write_mcap

    log = write_mcap(test_run._drive(4.0), tmp_path / "log.mcap")
    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove raises ImportError
    outcome = run(["run", str(bundle), str(log), "--foxglove", "--port", "0"])
    assert outcome.code == 2 and outcome.escaped is None, outcome.describe()
    (line,) = error_lines(outcome)
    assert "foxglove-sdk" in line and "learn2drive[live]" in line


def test_run_needs_an_output_or_foxglove(bundle, tmp_path):
    from learn2drive.io.mcap_writer import write_mcap

    log = write_mcap(test_run._drive(4.0), tmp_path / "log.mcap")
    outcome = run(["run", str(bundle), str(log)])
    assert outcome.code == 2, outcome.describe()
    assert "--foxglove" in error_lines(outcome)[0]
