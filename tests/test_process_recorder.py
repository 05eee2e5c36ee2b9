"""``ProcessRecorder`` (``bbs record``'s writer process) writes the bytes the in-process
recorder writes, and keeps its error semantics: an encoding error and a full disk are the
same one-line errors, a killed parent or a Ctrl-C still leave a finished file."""

from __future__ import annotations

import hashlib
import io
import os
import resource
import signal
import subprocess
import sys
import textwrap
import time
import tracemalloc
from pathlib import Path
from typing import Any

import pytest
import synthetic_agent as synthetic
from click.testing import CliRunner

from bbs_replay import MemorySink, seconds
from bbs_replay.cli import main
from bbs_replay.errors import ConfigError, WriteError
from bbs_replay.records import Reading
from bbs_replay.sim import build, load_scenario, simulate
from recorders import cores, process
from recorders.info import summarize_run
from recorders.process import ProcessRecorder
from recorders.reader import load
from recorders.recorder import McapRecorder

ROOT = Path(__file__).resolve().parents[1]
BBS = str(Path(sys.executable).parent / "bbs")


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def through_a_writer(rec: ProcessRecorder) -> bool:
    """Recorded by a writer process (not fallen back to this process)."""
    return not rec.inline and rec.writer_cpu_s > 0


#: ``bbs`` with each ProcessRecorder's writer reported on stderr once it finished
BBS_TELLING = [
    sys.executable,
    "-c",
    textwrap.dedent("""
    import sys
    from recorders import process
    finish = process.ProcessRecorder.finish
    def told(self, summary):
        try:
            finish(self, summary)
        finally:
            print(f"WRITER inline={self.inline} cpu={self.writer_cpu_s > 0}", file=sys.stderr)
    process.ProcessRecorder.finish = told
    sys.argv[0] = "bbs"
    from bbs_replay._entry import main
    main()
"""),
]
WROTE_IT = "WRITER inline=False cpu=True"


def record(cls: Any, path: Any, scenario: str, seed: int, policy: str | None = None,
           **options: Any) -> Any:  # fmt: skip
    sc = load_scenario(scenario)
    rec = cls(path, geometry=build(sc).world.geometry(), **options)
    simulate(sc, seed=seed, policy=policy, sinks=[rec])
    return rec


@pytest.mark.parametrize(
    ("scenario", "seed", "policy", "compression"),
    [
        ("default", 1, None, "zstd"),
        ("default", 7, "priority_wta", "lz4"),
        ("harder", 3, None, "zstd"),
        ("harder", 0, "consume_once", "none"),
        ("fast_voter", 2, None, "zstd"),
        ("fast_voter", 5, "plain_mean", "lz4"),
    ],
)
def test_the_same_bytes_as_the_in_process_recorder(
    tmp_path: Path, scenario: str, seed: int, policy: str | None, compression: str
) -> None:
    a, b = tmp_path / "inline.mcap", tmp_path / "process.mcap"
    inline = record(McapRecorder, a, scenario, seed, policy, compression=compression)
    rec = record(ProcessRecorder, b, scenario, seed, policy, compression=compression)
    assert not rec.inline and rec.writer_cpu_s > 0
    assert digest(a) == digest(b)
    assert rec.counts == inline.counts and rec.summary == inline.summary


def test_small_batches_and_chunks_give_the_same_bytes(tmp_path: Path) -> None:
    a, b = tmp_path / "inline.mcap", tmp_path / "process.mcap"
    record(McapRecorder, a, "default", 4, chunk_size=4096)
    rec = record(ProcessRecorder, b, "default", 4, chunk_size=4096, batch_ns=7_000_000)
    assert through_a_writer(rec) and digest(a) == digest(b)


def test_an_agent_without_a_world_and_an_open_file(tmp_path: Path) -> None:
    a, b = tmp_path / "inline.mcap", tmp_path / "process.mcap"
    synthetic.agent(3).run(seconds(20), seed=3, sinks=[McapRecorder(a)])
    with open(b, "wb") as f:
        rec = ProcessRecorder(f)
        synthetic.agent(3).run(seconds(20), seed=3, sinks=[rec])
    assert not rec.inline and digest(a) == digest(b)


def test_a_stream_without_a_descriptor_is_recorded_in_this_process(tmp_path: Path) -> None:
    a = tmp_path / "inline.mcap"
    record(McapRecorder, a, "default", 2)
    buf = io.BytesIO()
    rec = record(ProcessRecorder, buf, "default", 2)
    assert rec.inline and buf.getvalue() == a.read_bytes()


def test_a_real_time_run_is_refused() -> None:
    from bbs_replay.sinks import RunInfo

    run = RunInfo("0", "weighted", 100.0, True, 0, 1, {"components": []}, clock="wall")
    rec = ProcessRecorder(io.BytesIO())
    with pytest.raises(ConfigError, match="ThreadedRecorder"):
        rec.start(run)


def calls_of(seconds_: int) -> tuple[MemorySink, list[tuple[str, Any]]]:
    mem = MemorySink()
    synthetic.agent(5).run(seconds(seconds_), seed=5, sinks=[mem])
    calls: list[tuple[str, Any]] = [("reading", r) for r in mem.readings]
    calls += [("vote", v) for v in mem.votes] + [("output", o) for o in mem.outputs]
    calls.sort(key=lambda c: c[1].t_ns if c[0] != "vote" else c[1].arrival_ns)
    return mem, calls


def feed(rec: Any, mem: MemorySink, calls: list[tuple[str, Any]], bad_at: int) -> str:
    """The calls, a reading of a sensor the run does not have at ``bad_at``, as a runtime
    would make them: the first error stops the run and the sink is finished."""
    assert mem.run is not None and mem.summary is not None
    rec.start(mem.run)
    try:
        try:
            for i, (kind, x) in enumerate(calls):
                if i == bad_at:
                    rec.reading(Reading("nosuch", x.t_ns if kind != "vote" else x.arrival_ns, {}))
                getattr(rec, kind)(x)
        finally:
            rec.finish(mem.summary)
    except ConfigError as err:
        return str(err)
    raise AssertionError("no error")


def test_an_encoding_error_is_the_same_error_and_keeps_what_was_recorded(
    tmp_path: Path,
) -> None:
    mem, calls = calls_of(20)
    a, b = tmp_path / "inline.mcap", tmp_path / "process.mcap"
    want = feed(McapRecorder(a), mem, calls, bad_at=len(calls) // 2)
    rec = ProcessRecorder(b)
    got = feed(rec, mem, calls, bad_at=len(calls) // 2)
    assert got == want == "sensor 'nosuch' is not in the run's agent"
    assert through_a_writer(rec)
    assert digest(a) == digest(b)  # the records before the bad one, and the summary
    assert 0 < load(b).votes.height < len(mem.votes)


def test_a_full_disk_is_the_same_one_line_error(tmp_path: Path) -> None:
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full here")
    target = tmp_path / "run.mcap"
    target.symlink_to("/dev/full")
    messages = []
    made: list[ProcessRecorder] = []

    class Made(ProcessRecorder):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            made.append(self)

    for cls in (McapRecorder, Made):
        with pytest.raises(WriteError) as err:
            record(cls, target, "default", 1)
        messages.append(str(err.value))
    assert messages[0] == messages[1] == f"{target}: cannot write: No space left on device"
    assert not made[0].inline and made[0]._done  # the writer's error, and its done


def test_a_disk_that_fills_up_keeps_the_complete_chunks(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the writer inherits a file size limit: its writes past it fail (EFBIG) as on a full disk
    monkeypatch.setattr(process, "_SPARE", [])
    path = tmp_path / "run.mcap"
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (150_000, hard))
    try:
        sc = load_scenario("default")
        rec = ProcessRecorder(path, geometry=build(sc).world.geometry(), chunk_size=8192)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    with pytest.raises(WriteError, match=rf"^{path}: cannot write: File too large$"):
        simulate(sc, seed=1, sinks=[rec])
    assert not rec.inline and rec._done
    log = load(path)  # the chunks completed before the error are read back
    assert log.recovered and log.votes.height > 50
    fixed = tmp_path / "fixed.mcap"
    res = CliRunner().invoke(main, ["recover", str(path), "-o", str(fixed)])
    assert res.exit_code == 0, res.output
    assert load(fixed).votes.equals(log.votes)  # a whole file of the same records


def test_the_writer_finishes_the_file_when_the_simulation_is_killed(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    script = textwrap.dedent(f"""
        import os, signal
        from bbs_replay.sim import build, load_scenario, simulate
        from recorders.process import ProcessRecorder
        sc = load_scenario("default")
        rec = ProcessRecorder({str(path)!r}, geometry=build(sc).world.geometry())
        def progress(t):
            if t > 60e9:
                print(rec._proc.pid, flush=True)
                os.kill(os.getpid(), signal.SIGKILL)
        simulate(sc, seed=1, sinks=[rec], progress=progress)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=ROOT, timeout=120, check=False)  # fmt: skip
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    writer = int(proc.stdout.split()[0])
    deadline = time.monotonic() + 60
    while Path(f"/proc/{writer}").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    log = load(path)
    assert not log.recovered  # finished by the writer: a whole file
    info = summarize_run(path)
    assert info["interrupted"] is True
    assert 50 < log.votes["arrival_ns"].max() / 1e9 < 62  # type: ignore[operator]


def long_scenario(tmp_path: Path) -> Path:
    text = (ROOT / "fixtures" / "scenarios" / "default.toml").read_text()
    text = text.replace("length_m = 200.0", "length_m = 30000.0")
    text = text.replace("dock = { x = 195.0", "dock = { x = 29995.0")
    text = text.replace("duration_s = 240.0", "duration_s = 36000.0")
    assert "36000" in text and "29995" in text
    out = tmp_path / "long.toml"
    out.write_text(text)
    return out


@pytest.mark.parametrize("writer", ["process", "inline"])
def test_ctrl_c_during_bbs_record_leaves_a_finished_log(tmp_path: Path, writer: str) -> None:
    out = tmp_path / "run.mcap"
    cmd = [BBS, "record", "-o", str(out), "--scenario", str(long_scenario(tmp_path)),
           "--writer", writer]  # fmt: skip
    # a session of its own, signalled as a terminal does: the whole foreground group
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + 60
    while not (out.exists() and out.stat().st_size > 50_000):  # recording
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.02)
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
    for child in children:  # the writer, and it holds the log open: it is writing it
        fds = Path(f"/proc/{child}/fd").iterdir()
        assert out.resolve() in {f.resolve() for f in fds}, child
    os.killpg(proc.pid, signal.SIGINT)
    for child in children:  # the writer ignores it even when it reaches it
        os.kill(int(child), signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "(SIGINT)" in stderr and "is finished" in stderr and "Traceback" not in stderr
    assert len(children) == (1 if writer == "process" else 0)
    log = load(out)
    assert not log.recovered and log.votes.height > 0
    assert summarize_run(out)["interrupted"] is True


def test_bbs_record_writes_the_same_bytes_with_either_writer(tmp_path: Path) -> None:
    hashes = []
    for writer in ("process", "inline"):
        out = tmp_path / f"{writer}.mcap"
        proc = subprocess.run([*BBS_TELLING, "record", "-o", str(out), "--seed", "3",
                               "--writer", writer, "--compression", "lz4"], cwd=ROOT,
                              capture_output=True, text=True, timeout=120, check=False)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        assert (WROTE_IT in proc.stderr) == (writer == "process"), proc.stderr
        hashes.append(digest(out))
    assert hashes[0] == hashes[1]


def test_memory_on_the_simulations_side_is_flat_in_the_runs_length(tmp_path: Path) -> None:
    peaks = []
    for secs in (60, 600):
        rec = ProcessRecorder(tmp_path / f"{secs}.mcap")
        tracemalloc.start()
        synthetic.agent(1).run(seconds(secs), seed=1, sinks=[rec])
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        assert through_a_writer(rec)
    assert peaks[1] < peaks[0] * 1.5 + 200_000, peaks


def test_auto_uses_a_writer_only_when_a_core_is_free(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(process, "usable_cores", lambda: 2)
    monkeypatch.setattr(os, "getloadavg", lambda: (0.4, 0.0, 0.0))
    assert process.a_core_is_free()
    monkeypatch.setattr(os, "getloadavg", lambda: (2.5, 0.0, 0.0))  # both cores busy
    assert not process.a_core_is_free()
    monkeypatch.setattr(process, "usable_cores", lambda: 1)
    monkeypatch.setattr(os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    assert not process.a_core_is_free()
    monkeypatch.setattr(process, "usable_cores", lambda: 2)
    monkeypatch.delattr(os, "getloadavg")  # no load average: the cores decide
    assert process.a_core_is_free()


def test_bbs_record_to_standard_output_through_the_writer(tmp_path: Path) -> None:
    out = tmp_path / "stdout.mcap"
    with open(out, "wb") as f:
        proc = subprocess.run(
            [*BBS_TELLING, "record", "-o", "-", "--seed", "2", "--writer", "process"], stdout=f,
            stderr=subprocess.PIPE, text=True, timeout=120, check=False, cwd=ROOT,
        )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert WROTE_IT in proc.stderr, proc.stderr
    inline = tmp_path / "inline.mcap"
    record(McapRecorder, inline, "default", 2)
    assert digest(out) == digest(inline)


#: a writer that says it is ready, then ends with status 3 without finishing any file
DIES_AFTER_READY = (
    "import os, pickle, socket, struct, sys\n"
    "s = socket.socket(fileno=int(sys.argv[2]))\n"
    "m = pickle.dumps(('ready', 0.0))\n"
    "s.sendall(struct.pack('<I', len(m)) + m)\n"
    "socket.recv_fds(s, 1, 1)\n"
    "os._exit(3)\n"
)


def started(path: Path, seconds_: int = 20) -> tuple[ProcessRecorder, MemorySink, list[Any]]:
    mem, calls = calls_of(seconds_)
    rec = ProcessRecorder(path)
    assert not rec.inline and rec.ready(30)
    assert mem.run is not None
    rec.start(mem.run)
    assert not rec.inline
    return rec, mem, calls


def test_a_writer_killed_while_finishing_is_an_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import threading

    monkeypatch.setattr(process, "_SPARE", [])
    path = tmp_path / "run.mcap"
    rec, mem, calls = started(path, 12)  # 3 batches: fewer than may wait unacknowledged
    assert rec._proc is not None
    pid = rec._proc.pid
    os.kill(pid, signal.SIGSTOP)  # the batches queue in the socket; finish waits
    for kind, x in calls:
        getattr(rec, kind)(x)
    threading.Timer(0.5, os.kill, (pid, signal.SIGKILL)).start()
    assert mem.summary is not None
    with pytest.raises(WriteError, match="the writer process was killed by SIGKILL before"):
        rec.finish(mem.summary)


def test_a_writer_killed_in_the_run_is_an_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(process, "_SPARE", [])
    rec, mem, calls = started(tmp_path / "run.mcap")
    assert rec._proc is not None
    rec._proc.kill()
    rec._proc.wait()
    assert mem.summary is not None

    def run() -> None:
        try:
            for kind, x in calls:
                getattr(rec, kind)(x)
        finally:
            rec.finish(mem.summary)

    with pytest.raises(WriteError, match="killed by SIGKILL before finishing the file"):
        run()


def test_bbs_record_fails_when_the_writer_ends_without_finishing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(process, "_SPARE", [])
    monkeypatch.setattr(process, "_BOOT", DIES_AFTER_READY)
    out = tmp_path / "run.mcap"
    res = CliRunner().invoke(main, ["record", "-o", str(out), "--writer", "process",
                                    "--duration", "30"])  # fmt: skip
    assert res.exit_code == 1, res.output
    assert "exited (status 3) before finishing the file; nothing was written" in res.output
    assert "bbs recover" not in res.output  # an empty file: nothing to recover
    assert "recorded" not in res.output and "Traceback" not in res.output


@pytest.mark.parametrize("boot", ["import sys; sys.exit(2)", "import time; time.sleep(60)"])
def test_a_writer_that_does_not_start_is_replaced_by_this_process(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, boot: str
) -> None:
    monkeypatch.setattr(process, "_SPARE", [])
    monkeypatch.setattr(process, "_BOOT", boot)  # dies importing, or stuck
    monkeypatch.setattr(process, "_READY_TIMEOUT_S", 1.0)
    a, b = tmp_path / "inline.mcap", tmp_path / "process.mcap"
    record(McapRecorder, a, "default", 1)
    rec = record(ProcessRecorder, b, "default", 1)
    assert rec.inline and digest(a) == digest(b)


def test_at_exit_a_finished_writer_is_not_waited_for_and_a_spare_is_killed(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(process, "_SPARE", [])
    monkeypatch.setattr(process, "_UNREAPED", [])
    monkeypatch.setattr(process, "_FINISHING", [])
    slow = subprocess.Popen(["sleep", "30"])  # a writer that sent ``done`` but lingers
    process._UNREAPED.append(slow)  # type: ignore[arg-type]
    process.prestart()
    spare = process._SPARE[0][0]
    finishing = subprocess.Popen(["sleep", "0.5"])  # one still finishing its file
    process._FINISHING.append(finishing)  # type: ignore[arg-type]
    t = time.monotonic()
    process._reap_all()
    try:
        assert time.monotonic() - t < 5
        assert finishing.returncode == 0  # waited for
        assert spare.wait(timeout=5) == -signal.SIGKILL and slow.poll() is None
    finally:
        slow.kill()
        slow.wait()


def test_a_second_ctrl_c_while_the_writer_finishes_says_so(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    cmd = [BBS, "record", "-o", str(out), "--scenario", str(long_scenario(tmp_path)),
           "--writer", "process"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + 60
    while not (out.exists() and out.stat().st_size > 50_000):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.02)
    (writer,) = map(int, Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split())
    os.kill(writer, signal.SIGSTOP)  # finish waits for it
    try:
        os.kill(proc.pid, signal.SIGINT)
        time.sleep(1.5)
        os.kill(proc.pid, signal.SIGINT)  # the second, while finish waits
        time.sleep(0.3)
    finally:
        os.kill(writer, signal.SIGCONT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert "is being finished by the writer process" in stderr, stderr
    votes = int(stderr.split("the log holds ")[1].split()[0])
    log = load(out)  # whole when bbs record has exited: it waited for the writer
    assert not log.recovered and log.votes.height == votes > 0


def test_without_send_fds_no_writer_is_started(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import socket

    monkeypatch.setattr(process, "_SPARE", [])
    monkeypatch.delattr(socket, "send_fds")
    monkeypatch.delattr(os, "getloadavg")  # Windows has neither
    assert not process.a_core_is_free()
    process.prestart()
    assert process._SPARE == []
    res = CliRunner().invoke(main, ["record", "-o", str(tmp_path / "a.mcap"), "--duration",
                                    "5", "--writer", "process"])  # fmt: skip
    assert res.exit_code == 0, res.output
    # asked for a writer process: one line says why there is none
    assert "cannot hand a file to another process (no send_fds); recorded in this process" in (
        res.output)  # fmt: skip


def test_a_writer_that_cannot_be_spawned_records_here(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def popen(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("pass_fds not supported on Windows.")  # as Windows' subprocess

    monkeypatch.setattr(process, "_SPARE", [])
    monkeypatch.setattr(process.subprocess, "Popen", popen)
    process.prestart()
    assert process._SPARE == []
    a, b = tmp_path / "inline.mcap", tmp_path / "process.mcap"
    record(McapRecorder, a, "default", 1)
    rec = record(ProcessRecorder, b, "default", 1)
    assert rec.inline and digest(a) == digest(b)


def cgroup_tree(tmp_path: Path, membership: str, files: dict[str, str]) -> Path:
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    (tmp_path / "cgroup").write_text(membership)
    return tmp_path / "cgroup"


def test_a_cgroup_cpu_quota_limits_the_usable_cores(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    v2 = cgroup_tree(tmp_path / "v2", "0::/a/b\n", {
        "a/cpu.max": "100000 100000\n", "a/b/cpu.max": "max 100000\n"})  # fmt: skip
    assert cores.cgroup_cpu_quota(tmp_path / "v2", v2) == 1.0  # the parent's limit
    v2b = cgroup_tree(tmp_path / "v2b", "0::/\n", {"cpu.max": "150000 100000\n"})
    assert cores.cgroup_cpu_quota(tmp_path / "v2b", v2b) == 1.5
    v1 = cgroup_tree(tmp_path / "v1", "4:memory:/x\n3:cpu,cpuacct:/x\n", {
        "cpu,cpuacct/x/cpu.cfs_quota_us": "200000\n",
        "cpu,cpuacct/x/cpu.cfs_period_us": "100000\n",
        "cpu,cpuacct/cpu.cfs_quota_us": "-1\n"})  # fmt: skip
    assert cores.cgroup_cpu_quota(tmp_path / "v1", v1) == 2.0
    none = cgroup_tree(tmp_path / "none", "0::/\n", {"cpu.max": "max 100000\n"})
    assert cores.cgroup_cpu_quota(tmp_path / "none", none) is None
    assert cores.cgroup_cpu_quota(tmp_path, tmp_path / "missing") is None

    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0, 1}, raising=False)
    monkeypatch.setattr(os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    monkeypatch.setattr(cores, "cgroup_cpu_quota", lambda: 1.5)  # docker --cpus=1.5
    assert process.usable_cores() == 1 and not process.a_core_is_free()
    monkeypatch.setattr(cores, "cgroup_cpu_quota", lambda: None)
    assert process.usable_cores() == 2 and process.a_core_is_free()
    monkeypatch.setattr(os, "getloadavg", lambda: (1.4, 0.0, 0.0))  # less than a core idle
    assert not process.a_core_is_free()


def test_a_writer_that_fails_starting_is_one_warning_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(process, "_SPARE", [])
    # as a frozen app's sys.executable does with -c: a usage error, status 2
    boot = (
        "import sys\n"
        "print('Usage: bbs', file=sys.stderr)\n"
        "print(\"Error: No such option '-c'.\", file=sys.stderr)\n"
        "sys.exit(2)\n"
    )
    monkeypatch.setattr(process, "_BOOT", boot)
    out = tmp_path / "run.mcap"
    res = CliRunner().invoke(main, ["record", "-o", str(out), "--writer", "process",
                                    "--duration", "10"])  # fmt: skip
    assert res.exit_code == 0, res.output
    warnings = [ln for ln in res.output.splitlines() if ln.startswith("warning:")]
    assert warnings == [
        f"warning: {out}: the writer process exited (status 2) starting "
        "(Error: No such option '-c'.); recorded in this process"
    ], res.output
    assert "No such option" not in capfd.readouterr().err  # not the writer's own output
    assert not load(out).recovered


def test_a_recorder_closed_or_dropped_ends_its_writer(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import gc

    monkeypatch.setattr(process, "_SPARE", [])
    pids = []
    for i in range(5):
        dropped = ProcessRecorder(tmp_path / f"{i}.mcap")
        assert dropped._proc is not None
        pids.append(dropped._proc.pid)
        del dropped
    gc.collect()
    closed = ProcessRecorder(tmp_path / "closed.mcap")
    assert closed._proc is not None
    pids.append(closed._proc.pid)
    closed.close()
    assert [pid for pid in pids if Path(f"/proc/{pid}").exists()] == []
    path = tmp_path / "with.mcap"
    mem, calls = calls_of(20)
    assert mem.run is not None
    with pytest.raises(RuntimeError), ProcessRecorder(path) as rec:  # noqa: PT012
        rec.start(mem.run)
        for kind, x in calls[: len(calls) // 2]:
            getattr(rec, kind)(x)
        raise RuntimeError
    assert rec.finished and through_a_writer(rec)
    assert not load(path).recovered and summarize_run(path)["interrupted"] is True


def test_a_forked_child_does_not_take_the_spare_writer(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(process, "_SPARE", [])
    process.prestart()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        os.write(w, str(len(process._SPARE)).encode())
        os._exit(0)
    os.waitpid(pid, 0)
    os.close(w)
    assert os.read(r, 10) == b"0" and len(process._SPARE) == 1
    os.close(r)


def test_an_error_is_raised_within_a_few_batches_of_the_call(tmp_path: Path) -> None:
    mem, calls = calls_of(600)  # a socket buffer holds far more than the bound
    rec = ProcessRecorder(tmp_path / "run.mcap")
    assert rec.ready(30) and mem.run is not None and mem.summary is not None
    rec.start(mem.run)
    bad = len(calls) // 10
    t_of = [x.t_ns if kind != "vote" else x.arrival_ns for kind, x in calls]
    at = None
    with pytest.raises(ConfigError, match="nosuch"):  # noqa: PT012
        try:
            for i, (kind, x) in enumerate(calls):
                at = i
                if i == bad:
                    rec.reading(Reading("nosuch", t_of[i], {}))
                getattr(rec, kind)(x)
        finally:
            rec.finish(mem.summary)
    assert at is not None and at < len(calls) - 1  # not only at finish
    lag = (t_of[at] - t_of[bad]) / 1e9
    assert lag <= 6 * rec.batch_ns / 1e9, lag  # _IN_FLIGHT (4) + 2 batches


def test_a_batch_sent_whole_is_counted_when_a_signal_lands_just_after(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A second Ctrl-C that lands after a batch's last byte went out, before it was counted:
    the writer has that batch, so the counts ``bbs record`` prints when it stops waiting for
    the writer (no ``done`` from it) include it."""
    sc = load_scenario("default")
    sink = MemorySink()
    simulate(sc, seed=0, sinks=[sink], duration_ns=seconds(30))
    assert sink.run is not None
    rec = ProcessRecorder(tmp_path / "a.mcap", geometry=build(sc).world.geometry())
    rec.start(sink.run)
    write = ProcessRecorder._write
    frames = {"n": 0}

    def write_then_interrupt(self: ProcessRecorder, data: bytes) -> None:
        write(self, data)
        frames["n"] += 1
        if frames["n"] == 2:  # a batch's frame, out whole
            raise KeyboardInterrupt

    monkeypatch.setattr(ProcessRecorder, "_write", write_then_interrupt)
    sent = 0

    def feed() -> None:
        nonlocal sent
        for o in sink.outputs:  # outputs cut the batches
            rec.output(o)
            sent += 1

    with pytest.raises(KeyboardInterrupt):
        feed()
    monkeypatch.setattr(ProcessRecorder, "_write", write)
    # the batch went out with the output whose call was cut (the one that shipped it)
    assert rec.counts["outputs"] == sent + 1
    rec.close()
    assert through_a_writer(rec)
    assert load(tmp_path / "a.mcap").outputs.height == sent + 1


def test_a_second_ctrl_c_that_cuts_the_inline_finish_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """In-process recording: a Ctrl-C landing while the file's summary is written leaves a
    file without its footer; the message says so and how to make it whole (it said 'is
    finished'), and ``bbs recover`` does."""
    from recorders import mcapio

    def cut(self: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(mcapio.ChunkedWriter, "finish", cut)
    out = tmp_path / "run.mcap"
    res = CliRunner().invoke(main, ["record", "-o", str(out), "--duration", "5",
                                    "--writer", "inline"])  # fmt: skip
    assert res.exit_code == 130, res.output
    assert "was cut while being finished" in res.output and f"bbs recover {out}" in res.output
    assert "is finished" not in res.output
    monkeypatch.undo()
    fixed = tmp_path / "fixed.mcap"
    rec = CliRunner().invoke(main, ["recover", str(out), "-o", str(fixed)])
    assert rec.exit_code == 0, rec.output
    assert load(fixed).votes.height > 0
