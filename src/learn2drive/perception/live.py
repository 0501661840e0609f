"""The outputs of :class:`learn2drive.perception.run.Perception` served live over the Foxglove
WebSocket protocol (the ``foxglove-sdk`` package, the ``live`` extra), so a user watches the
system think.

Each topic of :data:`run.TOPICS` is one channel with the same ROS 2 schema and the same CDR bytes
as the annotated MCAP (:class:`learn2drive.perception.annotate.Messages`): the schema is the
message definition rosbags writes into the MCAP (``ros2msg``), so Foxglove shows the live server and
the file alike. The server advertises the Time capability and broadcasts each output's stamp, so
Foxglove's clock follows the log's. :func:`paced` replays outputs at a multiple of real time.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator

from learn2drive.errors import ParameterError
from learn2drive.perception.annotate import Messages, stamp_ns
from learn2drive.perception.run import TOPICS, Output

log = logging.getLogger(__name__)

#: The address the server binds to unless told otherwise: this machine only.
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
EXTRA = "live"


def require_sdk():
    """The ``foxglove`` package, or a ParameterError naming the extra that installs it."""
    try:
        import foxglove
    except ImportError:
        raise ParameterError(
            "--foxglove needs the foxglove-sdk package, which is not installed: "
            f"pip install 'learn2drive[{EXTRA}]'"
        ) from None
    return foxglove


class LiveServer:
    """A Foxglove WebSocket server on ``host``:``port`` (0: a free port, see :attr:`port`) with one
    channel per output topic. :meth:`publish` sends an output to the subscribed clients; use it as
    a context manager (or call :meth:`close`) to stop the server."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *, name="learn2drive"):
        foxglove = require_sdk()
        from foxglove.websocket import Capability

        self.messages = Messages()
        self._context = foxglove.Context()
        self._subscribed = threading.Event()
        self.channels = {}
        for topic, msgtype in TOPICS.items():
            text, _ = self.messages.store.generate_msgdef(msgtype, ros_version=2)
            schema = foxglove.Schema(name=msgtype, encoding="ros2msg", data=text.encode())
            self.channels[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding="cdr", context=self._context
            )
        try:
            self.server = foxglove.start_server(
                name=name,
                host=host,
                port=port,
                capabilities=[Capability.Time],
                server_listener=_listener(self._subscribed),
                context=self._context,
            )
        except RuntimeError as e:  # the SDK's error when the address cannot be bound
            raise OSError(f"cannot serve on {host}:{port}: {e}") from None
        self.host = host

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return self.server.port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def wait_for_client(self, timeout: float | None = None) -> bool:
        """Block until a client subscribes to a channel (or ``timeout`` s pass); True if one did."""
        return self._subscribed.wait(timeout)

    def publish(self, out: Output, ns: int) -> None:
        """Send ``out`` stamped ``ns`` (integer nanoseconds) and move the clients' clock there."""
        channel = self.channels[out.topic]
        if channel.has_sinks():
            channel.log(self.messages.serialize(out, ns), log_time=ns)
        self.server.broadcast_time(ns)

    def close(self) -> None:
        for channel in self.channels.values():
            channel.close()
        self.server.stop()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _listener(event: threading.Event):
    """A server listener that sets ``event`` when a client subscribes to a channel."""
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            event.set()

    return Listener()


def paced(
    results: Iterable[Output], rate: float, *, clock: Callable[[], float] = time.monotonic
) -> Iterator[Output]:
    """``results`` (in time order) yielded no sooner than their log time allows: the first at once,
    each later one when ``(t - t_first) / rate`` seconds of wall clock have passed; ``rate`` 0 as
    fast as they come."""
    if not rate >= 0:
        raise ParameterError(f"--rate must be 0 (as fast as possible) or positive, got {rate}")
    start = t0 = None
    for out in results:
        if rate > 0:
            if start is None:
                start, t0 = clock(), out.t
            wait = start + (out.t - t0) / rate - clock()
            if wait > 0:
                time.sleep(wait)
        yield out


def served(
    results: Iterable[Output], server: LiveServer, *, rate: float = 1.0, offset_ns: int = 0
) -> Iterator[Output]:
    """``results`` replayed at ``rate`` (:func:`paced`) and published on ``server`` as they pass,
    stamped as the annotated MCAP stamps them; yields each output after it was sent."""
    for out in paced(results, rate):
        server.publish(out, stamp_ns(out.t, offset_ns))
        yield out


__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "LiveServer", "paced", "require_sdk", "served"]
