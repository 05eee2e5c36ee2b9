"""The bbs log format: protobuf schemas, the MCAP recorder sink and the log reader.

    from recorders import McapRecorder, load
    agent.run(duration_ns, sinks=[McapRecorder("run.mcap")])
    log = load("run.mcap")       # a RunLog: polars frames of votes, outputs, events, ...

See docs/log-format.md.
"""

from typing import Any

__all__ = ["McapRecorder", "RunConfig", "RunLog", "load", "summarize"]


def __getattr__(name: str) -> Any:  # lazy: importing the package stays cheap
    if name == "McapRecorder":
        from .recorder import McapRecorder

        return McapRecorder
    if name == "load":
        from .reader import load

        return load
    if name == "summarize":
        from .info import summarize

        return summarize
    if name in ("RunConfig", "RunLog"):
        from bbs_replay import runlog

        return getattr(runlog, name)
    raise AttributeError(f"module 'recorders' has no attribute {name!r}")
