"""``ProcessRecorder``: record a simulated run in a writer process, off the simulation's core.

Why a process: an :class:`~recorders.recorder.McapRecorder` called on the simulation's
thread costs about 40% of a recorded default run (encoding each reading, vote, output and
world snapshot, the MCAP framing, the index, zstd), and a recorder called once per record
cannot go below about 21-24% in Python (``bench_sim.py --floor``: a sink that only packs each
call's values). A thread does not help: the encoding holds the GIL. ROS's ``rosbag record``
is a process of its own for the same reason. Here the simulation's side only appends each
call's object to a list (``vote`` and ``event`` *are* ``list.append``; ``reading``,
``output`` and ``world`` also cut the batch), and every ``batch_ns`` of simulated time turns
the batch into plain tuples, ``marshal``-s it and writes it to a socket; the writer process
rebuilds the very same calls and feeds them, in the same order, to an ``McapRecorder``. Same
calls, same recorder: the same bytes as recording in-process (``tests/test_process_recorder.py``
compares them), so ``bbs record`` may use either.

Why a fresh interpreter, not ``fork``: a forked writer shares the simulation's pages, and
every page the simulation then writes is copied (about 1,100 copy-on-write faults in a
default run) on top of forking a 180 MB process: 7-10 ms a run, a third of what recording in
a writer saves. The writer is started when the recorder is made, or before (:func:`prestart`;
``subprocess``, its imports about 0.2 s of CPU on the other core while the caller builds its
simulation), then waits for the run; the file is opened here at ``start`` (an error then is
raised at once, as before) and its descriptor handed to the writer, which writes the header
and the run's metadata (an error there, such as a world codec's, comes back as below).
``start`` waits at most 5 s for the writer to say it is ready; a writer that died starting
(a broken import, a frozen app's ``sys.executable``) or is stuck is ended and the run is
recorded in this process, :attr:`~ProcessRecorder.fallback` saying why in one line (the
writer's standard error goes to a temporary file, not the terminal; ``bbs record`` prints that
line as a warning). ``close()``, ``with ProcessRecorder(...)`` and dropping the recorder end
a writer that was never given a file.

Why batches of 4 simulated seconds (``batch_ns``): each write to the socket wakes the
writer, and a wake-up across cores costs the simulation's side tens of µs on this kind of
virtual machine; 1 s batches cost about 4 ms of CPU a default run more than 2-8 s ones
(measured: 126, 123, 122 and 122 ms). Four seconds of records are a few hundred objects.

What it costs and when to use it: the simulation's side pays about 18-20% of a recorded run
(the calls and the snapshots the runtime builds for any sink, the tuples, ``marshal``, the
socket) and the writer's work runs on another core, so a recorded run's wall time falls when
a core is free. The total CPU is *higher* than in-process (the writer's start-up, the batches
serialized and read once more): where every core is already busy (a sweep's workers) record
in-process. ``bbs record`` uses this recorder for a simulated run when a core is free
(:func:`a_core_is_free`: the affinity and a cgroup's CPU quota, and the load average),
``McapRecorder`` otherwise (``--writer`` chooses); never where ``socket.send_fds`` is missing
(Windows).

Semantics kept from the in-process recorder:

- **Errors.** A write error (a full disk) or an encoding error in the writer (a reading that
  does not fit its declared fields: :class:`~bbs_replay.errors.ConfigError`) is sent back and
  raised here, the same exception with the same one-line message, from a later batch's call
  or from ``finish``: the writer acknowledges each batch and this side waits when more than
  ``_IN_FLIGHT`` (4) are unacknowledged, so within ``_IN_FLIGHT + 2`` batches (24 simulated
  seconds by default) of the offending call, where the in-process recorder raised at it.
  The writer records nothing after the offending record and finishes the file as the
  in-process recorder does (after a write error: keeps the chunks already written, for
  ``bbs recover``).
- **A dead writer.** A writer that ends without finishing the file (killed, crashed) is a
  :class:`~bbs_replay.errors.WriteError` ("the writer process was killed by SIGKILL before
  finishing the file"), from the next batch's call or from ``finish``: never a success.
- **Signals.** The writer ignores SIGINT, SIGTERM and SIGHUP (a Ctrl-C reaches the whole
  process group): the simulation's side stops the run and ``finish`` tells the writer to
  finish the file. A second signal while ``finish`` waits stops the wait: the writer finishes
  the file on its own (:attr:`~ProcessRecorder.finishing`; :attr:`~ProcessRecorder.counts`
  are then what was sent to it) and this process waits for it at exit (at most 10 s; a further
  Ctrl-C ends the wait). If this process dies (killed, crashed), the writer reads the end of
  the socket, finishes the file with what it has (``interrupted`` in its summary) and exits.
- **Memory flat.** One batch is buffered here, at most ``_IN_FLIGHT`` more are in the
  socket (the acknowledgements give back-pressure when the writer falls behind); the
  writer's memory is the recorder's.

Not for real-time runs (use :class:`~recorders.threaded.ThreadedRecorder`): batches are cut
by log time, and the data a sensor returns must not be changed after the call for up to a
batch (true of the simulation's sensors and world, which build new values at each sample).
A target without a file descriptor (``io.BytesIO``), options that do not pickle (a world
codec object of the caller's), or a writer that cannot be started: recorded in this process
(:attr:`inline`), the same bytes.
"""

from __future__ import annotations

import atexit
import contextlib
import marshal
import os
import pickle
import select
import socket
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from bbs_replay.errors import BBSError, ConfigError, LogError, WriteError
from bbs_replay.records import EffectorOutput, Event, Mode, Reading
from bbs_replay.sinks import BaseSink, RunInfo, RunSummary
from bbs_replay.vote import Vote

from .cores import usable_cores
from .recorder import McapRecorder

# frames to the writer: kind (1 byte) and payload length (u32), then the payload
_FRAME = struct.Struct("<BI")
#: the writer's messages back: u32 length, then a pickled (what, value)
_U32 = struct.Struct("<I")
_BATCH_MARSHAL, _BATCH_PICKLE, _FLUSH, _FINISH, _START = range(5)
_SOCKET_BUFFER = 1 << 20  # about 100 batches
#: batches sent but not yet acknowledged by the writer before a batch's call waits: bounds
#: how far this side runs ahead (an error surfaces within this many batches + 2)
_IN_FLIGHT = 4
#: how long ``start`` waits for the writer's ``ready`` before recording in this process
_READY_TIMEOUT_S = 5.0
#: the writer's first lines: signals ignored before anything else, then this package
_BOOT = (
    "import signal\n"
    "for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):\n"
    "    signal.signal(s, signal.SIG_IGN)\n"
    "import sys\n"
    "sys.path.insert(0, sys.argv[1])\n"
    "from recorders.process import serve\n"
    "serve(int(sys.argv[2]))\n"
)
_ROOT = str(Path(__file__).resolve().parent.parent)


def a_core_is_free() -> bool:
    """Whether a writer process would have a core to itself: more than one usable core
    (:func:`usable_cores`: the affinity and the cgroup's CPU quota) and, by the last
    minute's load average, at least one of them idle (``load <= cores - 1``). Why the load:
    with every core busy the writer's start-up (0.2 s of CPU) and its work compete with the
    simulation, and a default ``bbs record`` took 1.3 s of wall time against 1.0 s in one
    process (load average 2.5 on 2 cores). Limits: the load average is the whole machine's
    (a container's own load is not told apart: a busy host means in-process), and a quota
    of 1.5 cores counts as one."""
    if not hasattr(socket, "send_fds"):  # no descriptors to hand over (Windows): no writer
        return False
    cores = usable_cores()
    if cores < 2:
        return False
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # no load average here: the cores decide
        return True
    return load <= cores - 1


class ProcessRecorder(BaseSink):
    """Record a simulated run to ``path`` (or an open binary file) in a writer process.

    Takes the :class:`~recorders.recorder.McapRecorder` options (``compression``,
    ``chunk_size``, ``geometry``, ``world``, ``metadata``, ...) and writes the same bytes it
    would; see the module's docstring for what differs (where errors surface). After
    ``finish``, :attr:`counts`, :attr:`summary` and :attr:`last_t_ns` are the writer's, and
    :attr:`writer_cpu_s` its CPU time (its start-up included: :attr:`writer_startup_cpu_s`)
    and :attr:`writer_maxrss_kb` its peak resident memory.
    """

    def __init__(
        self,
        path: str | Path | IO[bytes],
        *,
        batch_ns: int = 4_000_000_000,
        **recorder_options: Any,
    ) -> None:
        if isinstance(batch_ns, bool) or not isinstance(batch_ns, int) or batch_ns < 1:
            raise ConfigError(f"batch_ns must be an int >= 1, got {batch_ns!r}")
        self.recorder = McapRecorder(path, **recorder_options)  # the options checked here
        self.path = path
        self.batch_ns = batch_ns
        self._buf: list[Any] = []
        # Why ``vote`` and ``event`` are bound ``list.append``s: the sink's calls run 12,000
        # times a default run on the simulation's thread, and a C call costs a fraction of a
        # Python method (the kind of each record is told from its type when the batch is
        # shipped). ``reading``, ``output`` and ``world`` are methods that also cut the batch
        # (every agent has an effector, and the sensors sample whether a world exists or
        # not, so the buffer stays bounded: about 1.5 ms a run more than appends alone).
        self.vote = self._buf.append  # type: ignore[method-assign,assignment]
        self.event = self._buf.append  # type: ignore[method-assign,assignment]
        self._next_ship = 0
        self._proc: subprocess.Popen[bytes] | None = None
        self._sock: socket.socket | None = None
        self._fd = -1
        self._inbox = bytearray()  # the writer's messages, as they come
        self._pending = b""  # the frame being written, and how much of it is
        self._off = 0
        self._error: BaseException | None = None
        self._raised = False
        self._ready = False
        self._done = False  # the writer's ``done`` arrived: the file is finished
        self._sent = 0  # batches sent, and acknowledged by the writer (recorded, or skipped)
        self._acked = 0
        self._eof = False  # the writer's end of the socket is closed
        self.inline = False
        self.counts = dict(self.recorder.counts)
        self.finished = False
        self.summary: RunSummary | None = None
        self.last_t_ns = 0
        self.start_ns: int | None = None
        self.writer_cpu_s = 0.0
        self.writer_startup_cpu_s = 0.0
        self.writer_maxrss_kb = 0
        #: the writer was told to finish the file but this process stopped waiting (a
        #: second Ctrl-C): the writer finishes it on its own; :attr:`counts` are then what
        #: was sent to it
        self.finishing = False
        #: why a writer process was wanted but the run was recorded in this process (a
        #: writer that could not be started, died starting, or did not start in time)
        self.fallback: str | None = None
        self._options = b""
        try:
            self._options = pickle.dumps(recorder_options, protocol=pickle.HIGHEST_PROTOCOL)
            pickle.loads(self._options)
        except Exception:  # e.g. a world codec object of the caller's: in this process
            self._inline()
            return
        if not hasattr(socket, "send_fds"):  # no descriptors to hand over (Windows)
            self.fallback = "this system cannot hand a file to another process (no send_fds)"
            self._inline()
            return
        if not isinstance(path, str | Path) and not _has_fileno(path):  # a target with none
            self._inline()
            return
        self._spawn()

    def _spawn(self) -> None:
        if _SPARE:
            self._proc, self._sock = _SPARE.pop()
            self._fd = self._sock.fileno()
            return
        writer = _start_writer()
        if writer is None:
            self.fallback = "a writer process could not be started"
            self._inline()
            return
        self._proc, self._sock = writer
        self._fd = self._sock.fileno()

    def _close(self, kill: bool = False) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
        self._sock = None
        self._fd = -1
        if self._proc is not None:
            if kill:  # it has no file: ended and collected now
                with contextlib.suppress(OSError, subprocess.TimeoutExpired):
                    self._proc.kill()
                    self._proc.wait(timeout=5)
            elif self.finishing:
                _FINISHING.append(self._proc)
            err = self._proc.stderr
            if err is not None:
                with contextlib.suppress(OSError):
                    err.close()
            _reap(self._proc)
            self._proc = None

    def _writer_said(self) -> str:
        """The last line the writer wrote to its standard error ('' if none)."""
        err = self._proc.stderr if self._proc is not None else None
        if err is None:
            return ""
        try:
            err.seek(0, os.SEEK_END)
            err.seek(max(0, err.tell() - 4096))
            lines = err.read().decode("utf-8", "replace").splitlines()
        except (OSError, ValueError):
            return ""
        last = next((ln.strip() for ln in reversed(lines) if ln.strip()), "")
        return last[:200]

    def _wait_ready(self, timeout: float | None) -> bool:
        """Wait at most ``timeout`` seconds (``None``: as long as it takes) for the writer's
        ``ready``; ``False`` if it did not come (the writer died starting, or is stuck)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._ready and not self._eof and self._fd >= 0:
            left = None if deadline is None else deadline - time.monotonic()
            if (left is not None and left <= 0) or not select.select([self._fd], [], [], left)[0]:
                return False
            self._collect(block=False)
        return self._ready

    def _gone(self) -> WriteError:
        """The error for a writer that ended without finishing the file."""
        how = "ended"
        if self._proc is not None:
            try:
                code = self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                code = None
            if code is not None and code < 0:
                how = f"was killed by {_signal_name(-code)}"
            elif code is not None:
                how = f"exited (status {code})"
        said = self._writer_said()
        return WriteError(self._name(), OSError(
            f"the writer process {how} before finishing the file"
            + (f" ({said})" if said else "")))  # fmt: skip

    def _inline(self) -> None:
        """Record in this process (no writer): the recorder's own methods."""
        self.inline = True
        rec = self.recorder
        self.counts = rec.counts
        for name in ("reading", "vote", "output", "event", "world"):
            setattr(self, name, getattr(rec, name))

    def close(self) -> None:
        """Finish what was started (as interrupted, nothing lost) and let the writer go; a
        writer never started on a file is ended. Also ``with ProcessRecorder(...) as rec``
        (finished as interrupted on an exception, as :class:`McapRecorder` does)."""
        self._end(interrupted=True)

    def _end(self, interrupted: bool) -> None:
        if self.start_ns is not None and not self.finished:
            self.finish(RunSummary(end_ns=self.last_t_ns, interrupted=interrupted))
        self._close(kill=self.start_ns is None)

    def __enter__(self) -> ProcessRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._end(interrupted=exc_type is not None)

    def __del__(self) -> None:
        # dropped without close: a writer with no file is ended; one with a started file
        # reads the end of the socket and finishes it with what it received. Closed
        # already (bbs record closes it): nothing to do, so nothing a late Ctrl-C can cut
        if getattr(self, "_sock", None) is None and getattr(self, "_proc", None) is None:
            return
        with contextlib.suppress(Exception):
            self._close(kill=self.start_ns is None)

    def ready(self, timeout: float | None = None) -> bool:
        """Wait until the writer has started (imported what it needs); ``True`` if it has.
        Only for measuring: the run never needs to wait (its batches queue)."""
        return self.inline or self._wait_ready(timeout)

    # -- this process's side
    def start(self, run: RunInfo) -> None:
        if run.clock != "sim":
            raise ConfigError(
                "ProcessRecorder records simulated runs; use ThreadedRecorder in real time"
            )
        if self.inline:
            self.recorder.start(run)
            self.start_ns, self.last_t_ns = run.start_ns, run.start_ns
            return
        assert self._sock is not None
        if not self._wait_ready(_READY_TIMEOUT_S):  # died starting, or stuck: record here
            why = f"did not start in {_READY_TIMEOUT_S:g} s"
            if self._eof and self._proc is not None:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    why = f"exited (status {self._proc.wait(timeout=5)}) starting"
            said = self._writer_said()
            self.fallback = f"the writer process {why}" + (f" ({said})" if said else "")
            self._close(kill=True)
            self._inline()
            self.recorder.start(run)
            self.start_ns, self.last_t_ns = run.start_ns, run.start_ns
            return
        path = self.path
        opened: IO[bytes] | None = None
        if isinstance(path, str | Path):
            try:
                opened = open(path, "wb")  # noqa: SIM115 - closed once handed over, below
            except OSError as err:
                raise WriteError(path, err) from err
            fd, name = opened.fileno(), str(path)
        else:
            path.flush()
            fd, name = path.fileno(), str(getattr(path, "name", "<stream>"))
        self.start_ns = self.last_t_ns = run.start_ns
        self._next_ship = run.start_ns + self.batch_ns
        try:
            try:
                socket.send_fds(self._sock, [b"S"], [fd])
            except OSError:  # the writer is gone before it began: record here instead
                self.fallback = "the writer process ended before the run began"
                self._close(kill=True)
                self._inline()
                if opened is not None:
                    opened.close()
                    opened = None
                self.recorder.start(run)
                self.start_ns, self.last_t_ns = run.start_ns, run.start_ns
                return
            self._send(_START, pickle.dumps((name, self._options, run)))
        finally:
            if opened is not None:
                opened.close()  # the writer holds its own descriptor of the file

    def reading(self, reading: Reading) -> None:
        self._buf.append(reading)
        if reading.t_ns >= self._next_ship:
            self._next_ship = reading.t_ns + self.batch_ns
            self._ship()

    def output(self, output: EffectorOutput) -> None:
        self._buf.append(output)
        if output.t_ns >= self._next_ship:
            self._next_ship = output.t_ns + self.batch_ns
            self._ship()

    def world(self, t_ns: int, snapshot: Mapping[str, Any]) -> None:
        self._buf.append((t_ns, snapshot))
        if t_ns >= self._next_ship:
            self._next_ship = t_ns + self.batch_ns
            self._ship()

    def flush(self) -> None:
        """Send what is buffered and have the writer close its open chunk."""
        if self.inline:
            self.recorder.flush()
        elif self._fd >= 0 and not self.finished and self.start_ns is not None:
            self._ship()
            self._send(_FLUSH, b"")

    def _ship(self, check: bool = True) -> None:
        """Send the buffered calls as one batch; raise an error the writer reported."""
        buf = self._buf
        if buf:
            # Why plain tuples: ``marshal`` (about 1.4x faster than ``pickle`` here, and no
            # Python call per record) takes only exact built-in types; the writer tells the
            # kinds apart by their lengths (vote 8, output 7, event 4, reading 3, snapshot 2).
            # The counts as sent (the writer's replace them at ``done``): what the log holds
            # if this process stops waiting for the writer (a second Ctrl-C in ``finish``).
            vote_t, reading_t, output_t = Vote, Reading, EffectorOutput
            items: list[Any] = []
            add = items.append
            nr = no = nv = nw = 0
            for x in buf:
                c = type(x)
                if c is reading_t:
                    add((x.sensor, x.t_ns, x.data))
                    nr += 1
                elif c is output_t:
                    add((x.effector, x.t_ns, x.value, int(x.mode), x.n_live, x.winner,
                         x.clamped))  # fmt: skip
                    no += 1
                elif c is vote_t:
                    add(tuple(x))
                    nv += 1
                elif c is tuple:
                    add(x)
                    nw += 1
                elif c is Event:
                    add((x.t_ns, x.kind, x.component, x.detail))
                else:  # a subclass, from a user's code: kept as it is, pickled
                    add(x)
                    nr += isinstance(x, Reading)
                    no += isinstance(x, EffectorOutput)
                    nv += isinstance(x, Vote)
            ne = len(buf) - nr - no - nv - nw
            last = buf[-1]
            if type(last) is tuple:
                t = last[0]
            elif isinstance(last, vote_t):
                t = last.arrival_ns
            else:
                t = last.t_ns
            buf.clear()
            try:
                payload, kind = marshal.dumps(items), _BATCH_MARSHAL
            except ValueError:  # not plain values (numpy scalars, a user's mapping...)
                payload = pickle.dumps(items, protocol=pickle.HIGHEST_PROTOCOL)
                kind = _BATCH_PICKLE
            whole = False
            try:
                self._send(kind, payload)
                whole = True
            finally:
                # counted once sent whole (a cut frame is dropped there), also when a
                # signal's exception (a second Ctrl-C) lands after the frame's last byte
                # went out and before this line: the writer has the batch then
                if whole or self._off >= len(self._pending):
                    self._sent += 1
                    counts = self.counts
                    counts["readings"] += nr
                    counts["outputs"] += no
                    counts["votes"] += nv
                    counts["world"] += nw
                    counts["events"] += ne
                    self.last_t_ns = max(self.last_t_ns, t)
        if check:
            # at most ``_IN_FLIGHT`` batches ahead of the writer: an error it reports is
            # raised within a few batches of the call, not a socket buffer later
            while (
                self._sent - self._acked > _IN_FLIGHT and self._error is None
                and not self._eof and self._fd >= 0
            ):  # fmt: skip
                select.select([self._fd], [], [])
                self._collect(block=False)
            self._check()

    def _send(self, kind: int, payload: bytes) -> None:
        self._write(_FRAME.pack(kind, len(payload)) + payload)

    def _write(self, data: bytes) -> None:
        """Write ``data`` whole to the writer (blocking: back-pressure). A signal's exception
        (a second Ctrl-C) may cut it: the rest is kept and goes first at the next write
        (``finish`` writes one)."""
        if self._off < len(self._pending):
            data = self._pending[self._off :] + data
        self._pending, self._off = data, 0
        view = memoryview(data)
        try:
            while self._off < len(data):
                self._off += os.write(self._fd, view[self._off :])
        except OSError as err:  # the writer is gone
            self._pending, self._off = b"", 0
            self._collect(block=True)
            if self._error is None:
                self._error = self._gone() if self._eof else WriteError(self._name(), OSError(
                    f"the writer process died ({err.strerror or err})"))  # fmt: skip
            self._raise()
        self._pending, self._off = b"", 0

    def _name(self) -> str:
        p = self.path
        return str(p) if isinstance(p, str | Path) else str(getattr(p, "name", "<stream>"))

    def _check(self) -> None:
        if self._error is None and self._fd >= 0 and select.select([self._fd], [], [], 0)[0]:
            self._collect(block=False)
            if self._eof and not self._done and self._error is None:
                self._error = self._gone()  # died in the run: its file is not finished
        if self._error is not None and not self._raised:
            self._raise()

    def _raise(self) -> None:
        assert self._error is not None
        self._raised = True
        raise self._error

    def _collect(self, block: bool) -> None:
        """Read the writer's messages: ``ready``, an ``error``, and (``block``: until) its
        final result, ``done`` (or the end of the socket: the writer is gone)."""
        while self._fd >= 0:
            while len(self._inbox) >= 4:  # whole messages first
                (n,) = _U32.unpack_from(self._inbox)
                if len(self._inbox) < 4 + n:
                    break
                what, value = pickle.loads(self._inbox[4 : 4 + n])
                del self._inbox[: 4 + n]
                if what == "ack":
                    self._acked += 1
                elif what == "ready":
                    self._ready = True
                    self.writer_startup_cpu_s = value
                elif what == "error":
                    if self._error is None:
                        self._error = _rebuild(value)
                elif what == "done":
                    self._done = True
                    self.counts = value["counts"]
                    self.summary = value["summary"]
                    self.last_t_ns = value["last_t_ns"]
                    self.writer_cpu_s = value["cpu_s"]
                    self.writer_maxrss_kb = value["maxrss_kb"]
                    return
            if not block and not select.select([self._fd], [], [], 0)[0]:
                return
            try:
                data = os.read(self._fd, 1 << 16)
            except OSError:
                data = b""
            if not data:
                self._eof = True  # the writer is gone
                return
            self._inbox += data

    def finish(self, summary: RunSummary) -> None:
        """Send the last batch and the summary, wait for the writer to finish the file,
        then raise the writer's error if it is still unraised."""
        if self.finished:
            return
        self.finished = True
        if self.inline:
            rec = self.recorder
            rec.finish(summary)
            self.counts, self.summary, self.last_t_ns = rec.counts, rec.summary, rec.last_t_ns
            return
        try:
            if self.start_ns is not None:
                with contextlib.suppress(BBSError, OSError):  # raised below, once finished
                    self._ship(check=False)
                    self._send(_FINISH, pickle.dumps(summary))
            if self._sock is not None:
                with contextlib.suppress(OSError):
                    self._sock.shutdown(socket.SHUT_WR)  # the end of the batches
            self._collect(block=True)
            if not self._done and self._error is None and self.start_ns is not None:
                # the writer ended without ``done`` (killed, crashed): its file is not
                # finished, and the run must not be reported as recorded
                self._error = self._gone()
        except BaseException:  # a second Ctrl-C: the writer finishes the file on its own
            self.finishing = self.start_ns is not None and not self._eof and not self._done
            raise
        finally:
            self._close()
        if self.summary is None:
            self.summary = summary
        if self._error is not None and not self._raised:
            self._raise()


def _start_writer() -> tuple[subprocess.Popen[bytes], socket.socket] | None:
    """A new writer process and this side's socket to it (``None`` if none can start)."""
    ours, theirs = socket.socketpair()
    try:
        for s in (ours, theirs):
            with contextlib.suppress(OSError):
                s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, _SOCKET_BUFFER)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _SOCKET_BUFFER)
        # a process group of its own: a Ctrl-C at the terminal is for this process, which
        # stops the run and then tells the writer to finish (it also ignores the signals)
        # its standard error to a file of its own, not the user's terminal: read back only to
        # say in one line why a writer failed (a traceback, a frozen app's usage error)
        try:
            err: Any = tempfile.TemporaryFile()  # noqa: SIM115 - closed with the writer
        except OSError:
            err = subprocess.DEVNULL
        proc = subprocess.Popen(
            [sys.executable, "-c", _BOOT, _ROOT, str(theirs.fileno())],
            pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, stderr=err,
            process_group=0,
        )  # fmt: skip
        proc.stderr = err if err is not subprocess.DEVNULL else None
    except Exception:  # OSError, or Windows' assertion on pass_fds: no writer
        ours.close()
        return None
    finally:
        theirs.close()
    return proc, ours


#: writers started ahead (:func:`prestart`), for the next recorders made in this process
_SPARE: list[tuple[subprocess.Popen[bytes], socket.socket]] = []


def prestart() -> None:
    """Start a writer process now, for the next :class:`ProcessRecorder` made in this
    process. Why: the writer's imports take about 0.2 s of CPU; ``bbs record`` starts one
    before it loads and builds the simulation (about as long), so that it is ready when the
    run begins. An unused one exits when this process does; one is kept at most."""
    if _SPARE or not hasattr(socket, "send_fds"):  # a writer could not be handed a file
        return
    writer = _start_writer()
    if writer is not None:
        _SPARE.append(writer)


def _has_fileno(stream: Any) -> bool:
    try:
        stream.fileno()
    except (AttributeError, OSError, ValueError):  # io.BytesIO: UnsupportedOperation
        return False
    return True


#: writers that had finished their file but not yet exited when their recorder finished
_UNREAPED: list[subprocess.Popen[bytes]] = []


def _reap(proc: subprocess.Popen[bytes] | None = None) -> None:
    """Collect the writers that have exited. Why not wait for ``proc``: the writer has
    finished and closed the file before it says so (``done``); what is left is its exit,
    which the run need not wait for (collected at the next recorder's finish, or at exit)."""
    if proc is not None:
        _UNREAPED.append(proc)
    for p in list(_UNREAPED):
        if p.poll() is not None:
            _UNREAPED.remove(p)


#: writers that were told to finish a file but whose ``done`` never came (a second Ctrl-C
#: while ``finish`` waited): waited for at exit, so the file is whole when this process ends
_FINISHING: list[subprocess.Popen[bytes]] = []


@atexit.register
def _reap_all() -> None:
    """At exit: kill an unused spare writer (it has no file), wait only for a writer that is
    still finishing a file (at most 10 s; a Ctrl-C ends the wait, without a traceback). The
    others have finished theirs (``done``): nothing to wait for."""
    while _SPARE:
        proc, sock = _SPARE.pop()
        with contextlib.suppress(OSError):
            sock.close()
            proc.kill()
    try:
        for p in _FINISHING:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=10)
    except KeyboardInterrupt:
        pass
    _FINISHING.clear()
    _UNREAPED.clear()


def _forget_writers() -> None:
    """In a forked child: the parent's writers are not this process's (its copy of a spare's
    socket is closed; the parent's still holds it)."""
    for _proc, sock in _SPARE:
        with contextlib.suppress(OSError):
            sock.close()
    _SPARE.clear()
    _UNREAPED.clear()
    _FINISHING.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_writers)


def _signal_name(signum: int) -> str:
    from bbs_replay.stop import signal_name

    return signal_name(signum)


def _rebuild(value: Any) -> BaseException:
    cls, args, state = value
    exc: BaseException = cls.__new__(cls)
    exc.args = args
    exc.__dict__.update(state)
    return exc


def _describe(err: BaseException) -> tuple[Any, ...]:
    """The writer's error, for the other process to raise it again: the same class and
    message (``WriteError`` and the others of ``bbs_replay.errors`` take other ``__init__``
    arguments than their ``args``, so they are rebuilt from their state, not pickled)."""
    value = (type(err), err.args, dict(err.__dict__))
    try:
        _rebuild(pickle.loads(pickle.dumps(value)))
    except Exception:  # a class or state that does not pickle: its type and message
        return (LogError, (f"the writer process: {type(err).__name__}: {err}",), {})
    return value


# -- the writer process
def serve(fd: int) -> None:
    """The writer's main (``_BOOT`` calls it): say it is ready, take the file and the run,
    then feed the batches to an ``McapRecorder`` until told to finish, or until the other end
    is closed (the simulation's process died: the file is finished as it is)."""
    sock = socket.socket(fileno=fd)

    def tell(what: str, value: Any) -> None:
        data = pickle.dumps((what, value))
        with contextlib.suppress(OSError):
            sock.sendall(_U32.pack(len(data)) + data)

    ack_msg = pickle.dumps(("ack", None))
    ack_msg = _U32.pack(len(ack_msg)) + ack_msg

    def ack() -> None:
        with contextlib.suppress(OSError):
            sock.sendall(ack_msg)

    t = os.times()
    tell("ready", t.user + t.system)
    try:
        _msg, fds, _flags, _addr = socket.recv_fds(sock, 1, 1)
    except OSError:
        return
    if not fds:
        return  # the recorder was never started
    r = sock.makefile("rb", buffering=1 << 16)
    rec: McapRecorder | None = None
    failed = False
    summary: RunSummary | None = None
    read, unpack, loads = r.read, _FRAME.unpack, marshal.loads
    vote_t, reading_t, output_t, event_t, mode_t = Vote, Reading, EffectorOutput, Event, Mode
    while True:
        # the end of the socket, or ECONNRESET: the simulation's process died with messages
        # of ours unread (Linux resets the connection then, after what it had sent is read)
        try:
            head = read(_FRAME.size)
            if len(head) < _FRAME.size:
                break  # the simulation's process is gone
            kind, n = unpack(head)
            payload = read(n)
        except OSError:
            break
        if len(payload) < n or kind > _START:
            break  # cut short, or not a frame of this module: the end
        if failed and kind != _FINISH:
            if kind <= _BATCH_PICKLE:
                ack()
            continue  # nothing is recorded after the record that failed
        try:
            if kind == _BATCH_MARSHAL:
                items = loads(payload)
            elif kind == _BATCH_PICKLE:
                items = pickle.loads(payload)
            elif kind == _FINISH:
                summary = pickle.loads(payload)
                break
            elif kind == _START:
                name, options, run = pickle.loads(payload)
        except Exception:  # a frame cut by a signal in the other process: the end
            break
        try:
            if kind == _START:
                rec = McapRecorder(name, **pickle.loads(options))
                rec._opened = open(fds[0], "wb")  # noqa: SIM115 - the recorder closes it
                rec.start(run)
            elif kind == _FLUSH:
                assert rec is not None
                rec.flush()
            else:
                assert rec is not None
                vote, output, reading = rec.vote, rec.output, rec.reading
                for x in items:
                    if type(x) is not tuple:
                        _replay_one(rec, x)
                        continue
                    k = len(x)
                    if k == 3:
                        reading(reading_t(*x))
                    elif k == 7:
                        e, t, v, m, nl, w, c = x
                        output(output_t(e, t, v, mode_t(m), nl, w, c))
                    elif k == 8:
                        vote(vote_t(*x))
                    elif k == 2:
                        rec.world(*x)
                    else:
                        rec.event(event_t(*x))
        except Exception as err:
            failed = True
            tell("error", _describe(err))
        if kind <= _BATCH_PICKLE:
            ack()  # after its error, if any: the other side sees the error first
    if rec is None:
        return
    if summary is None:  # the other end closed without finishing: keep what was recorded
        summary = RunSummary(end_ns=rec.last_t_ns, interrupted=True)
    try:
        rec.finish(summary)
    except Exception as err:
        if not failed:
            tell("error", _describe(err))
    import resource

    t = os.times()
    result = {
        "counts": rec.counts, "summary": rec.summary, "last_t_ns": rec.last_t_ns,
        "cpu_s": t.user + t.system,
        "maxrss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
    }  # fmt: skip
    tell("done", result)


def _replay_one(rec: McapRecorder, x: Any) -> None:
    if isinstance(x, Vote):
        rec.vote(x)
    elif isinstance(x, Reading):
        rec.reading(x)
    elif isinstance(x, EffectorOutput):
        rec.output(x)
    else:
        rec.event(x)
