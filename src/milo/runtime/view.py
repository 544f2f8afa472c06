"""Live view (``milo guide --view``): the run's topics, as it goes, in the Foxglove viewer.

The live view is the recorder with another output: the same topics and schemas as the MCAP recording
(camera, BEV, LiDAR points, the robot's frame, commands before and after the safety filter, the
D-pad state, faults and events), published on Foxglove's WebSocket server instead of written to a
file, so one Foxglove layout shows a live run and its recording alike. Open Foxglove and connect to
``ws://127.0.0.1:8765`` (the server binds to this machine only unless told otherwise).

The loops only put a reference on the recorder's bounded queue; when the viewer's encoding falls
behind, messages are dropped and counted, never waited for. Needs the ``[view]`` extra
(``foxglove-sdk``).
"""

from __future__ import annotations

from typing import Any

from milo.runtime.record import SCHEMAS, Recorder, dumps

DEFAULT_PORT = 8765


class ViewUnavailableError(ImportError):
    """The live view's package is not installed."""


class FoxgloveOutput:
    """The recorder's output on a Foxglove WebSocket server (same topic and schema names)."""

    def __init__(self, host: str, port: int) -> None:
        try:
            import foxglove
        except ImportError as e:
            raise ViewUnavailableError("--view needs the Foxglove SDK: pip install -e '.[view]'") from e
        self._foxglove = foxglove
        self.server = foxglove.start_server(name="milo", host=host, port=port)
        self._channels: dict[str, Any] = {}

    def write(self, topic: str, schema_name: str, t_ns: int, data: bytes) -> None:
        ch = self._channels.get(topic)
        if ch is None:
            fg = self._foxglove
            schema = fg.Schema(name=schema_name, encoding="jsonschema", data=dumps(SCHEMAS[schema_name]))
            ch = self._channels[topic] = fg.Channel(topic, schema=schema, message_encoding="json")
        ch.log(data, log_time=t_ns)

    def metadata(self, name: str, data: dict[str, str]) -> None:
        """Metadata only matters in a file."""

    def flush(self) -> None:
        """Messages go out as they are logged."""

    def finish(self) -> None:
        self.server.stop()

    def close(self) -> None:
        """Nothing left to release after ``finish``."""


class LiveView(Recorder):
    """A runtime sink that publishes the run on a Foxglove live server (``start`` opens the server)."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, *, queue_len: int = 64) -> None:
        super().__init__(f"ws://{host}:{port}", queue_len=queue_len)
        self.host, self.port = host, port

    def _open_output(self) -> FoxgloveOutput:
        return FoxgloveOutput(self.host, self.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"
