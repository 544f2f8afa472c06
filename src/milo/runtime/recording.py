"""Reading a recording back and repairing one a crash cut short: ``milo.robot.recording``, under the
runtime's name (the reader lives beside the ``replay`` backend that plays it; the runtime only writes,
``milo.runtime.record``)."""

from milo.robot.recording import (
    MCAP_MAGIC,
    BevFrame,
    Command,
    Lazy,
    LogEvent,
    Recording,
    RecordingError,
    Stamped,
    read_recording,
    recover,
)

__all__ = ["MCAP_MAGIC", "BevFrame", "Command", "Lazy", "LogEvent", "Recording", "RecordingError", "Stamped",
           "read_recording", "recover"]
