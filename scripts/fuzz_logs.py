"""The larger fuzz run behind issue 15's closing figures (the suite runs a small one).

    python scripts/fuzz_logs.py [--mutations N] [--scenarios N] [--options N] [--seed S]

1. ``N`` seeded mutations of each fixture log (byte changes, random runs, cuts, duplicated,
   deleted and zeroed regions): ``load`` and ``bbs info``'s summary on every one, and on every
   tenth ``bbs replay``, ``bbs doctor`` and ``bbs recover`` through the command line.
2. Scenario fuzz: the default scenario with one number replaced by an extreme or random
   value, parsed and (when accepted) simulated for a second.
3. Command-line fuzz: ``bbs replay`` / ``bbs report`` / ``bbs record`` with random numbers
   in their numeric options.

Counts tracebacks (an exception that is not a one-line error), hangs (over 20 s) and silent
data changes (a mutant read with different data and no word); all three must be 0.
"""

from __future__ import annotations

import argparse
import random
import re
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path
from types import FrameType

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from click.testing import CliRunner  # noqa: E402
from fuzzing import Outcome, fuzz  # noqa: E402

from bbs_replay.cli import main  # noqa: E402
from bbs_replay.errors import BBSError  # noqa: E402

EXTREMES = ["0", "-1", "1e-300", "1e300", "1e20", "-1e20", "1000000000", "nan", "inf", "-0.0",
            "0.001", "9223372036854775808", "2", "3.5", '"x"', "true", "[1, 2]"]  # fmt: skip


class Hang(BaseException):
    pass


def _alarm(signum: int, frame: FrameType | None) -> None:
    raise Hang


def cli_ok(args: list[str]) -> str | None:
    """None when ``bbs args`` ends with exit 0/1/2 and no traceback, else what went wrong."""
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(20)
    try:
        res = CliRunner().invoke(main, args)
    except Hang:
        return f"hang: bbs {' '.join(args)}"
    finally:
        signal.alarm(0)
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        tb = "".join(traceback.format_exception(res.exception)[-3:])
        return f"traceback: bbs {' '.join(args)}: {tb}"
    if res.exit_code not in (0, 1, 2):
        return f"exit {res.exit_code}: bbs {' '.join(args)}"
    return None


def cli_extra(work: Path) -> tuple[list[str], object]:
    problems: list[str] = []
    count = {"n": 0}

    def extra(path: Path) -> None:
        count["n"] += 1
        if count["n"] % 10:
            return
        fixed = str(work / "fixed.mcap")
        for args in (["replay", str(path)], ["doctor", str(path)],
                     ["recover", str(path), "-o", fixed, "--force"]):  # fmt: skip
            bad = cli_ok(args)
            if bad:
                problems.append(bad)

    return problems, extra


def scenario_fuzz(n: int, rng: random.Random) -> tuple[int, int, list[str]]:
    from bbs_replay.sim import build, parse_scenario
    from bbs_replay.timeutil import seconds

    text = (ROOT / "bbs_replay" / "sim" / "scenarios" / "default.toml").read_text()
    lines = text.splitlines()
    numeric = [i for i, ln in enumerate(lines) if re.match(r"\s*\w+\s*=\s*[-\d.]", ln)]
    accepted = refused = 0
    bad: list[str] = []
    signal.signal(signal.SIGALRM, _alarm)
    for _ in range(n):
        i = rng.choice(numeric)
        key = lines[i].split("=")[0].strip()
        value = rng.choice([*EXTREMES, str(rng.uniform(-1e3, 1e3)), str(rng.randint(-5, 50))])
        mutated = "\n".join([*lines[:i], f"{key} = {value}", *lines[i + 1 :]])
        signal.alarm(20)
        try:
            sc = parse_scenario(mutated, source="fuzz.toml")
            setup = build(sc)
            setup.agent.run(seconds(1), seed=setup.seed, world=setup.world,
                            physics_period_ns=setup.physics_period_ns)  # fmt: skip
            accepted += 1
        except BBSError as err:
            refused += 1
            if "\n" in str(err):
                bad.append(f"two-line error for {key} = {value}: {err}")
        except Hang:
            bad.append(f"hang: {key} = {value}")
        except Exception:
            bad.append(f"traceback: {key} = {value}: {traceback.format_exc(limit=-2)}")
        finally:
            signal.alarm(0)
    return accepted, refused, bad


def option_fuzz(n: int, rng: random.Random, work: Path) -> tuple[int, list[str]]:
    log = str(ROOT / "fixtures" / "logs" / "synthetic.mcap")
    forms = [
        lambda v: ["replay", log, "--scale-lifetime", v],
        lambda v: ["replay", log, "--scale-lifetime", f"cruise={v}"],
        lambda v: ["replay", log, "--add-latency", v],
        lambda v: ["replay", log, "--add-latency", f"{v}ms"],
        lambda v: ["replay", log, "--scale-priority", f"cruise={v}"],
        lambda v: ["replay", log, "--set-priority", f"cruise={v}"],
        lambda v: ["replay", log, "--p-max", v],
        lambda v: ["replay", log, "--start", v],
        lambda v: ["report", log, "--no-shapley", "--end", v],
        lambda v: ["record", "-o", str(work / "r.mcap"), "--force", "--duration", v,
                   "--seed", str(rng.randint(0, 5))],
        lambda v: ["record", "-o", str(work / "r.mcap"), "--force", "--duration", "1",
                   "--seed", v],
    ]  # fmt: skip
    bad: list[str] = []
    for _ in range(n):
        value = rng.choice([*EXTREMES, f"{rng.uniform(-100, 100):.3g}", "1e30s", "2days"])
        args = rng.choice(forms)(value.strip('"'))
        problem = cli_ok(args)
        if problem:
            bad.append(problem)
    return n, bad


def without_data_crc(data: bytes) -> bytes:
    """``data`` with its DataEnd record's CRC set to 0 (none written)."""
    import struct

    fpos = len(data) - 8 - 29
    (summary_start,) = struct.unpack_from("<Q", data, fpos + 9)
    d = bytearray(data)
    d[summary_start - 4 : summary_start] = bytes(4)
    return bytes(d)


def main_() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mutations", type=int, default=2000, help="per fixture log")
    ap.add_argument("--scenarios", type=int, default=400)
    ap.add_argument("--options", type=int, default=300)
    ap.add_argument("--seed", type=int, default=15)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    total, nocrc = Outcome(), Outcome()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        cli_problems, extra = cli_extra(work)
        for src in sorted((ROOT / "fixtures" / "logs").glob("*.mcap")):
            out = fuzz(src, work, a.mutations, a.seed, extra=extra)  # type: ignore[arg-type]
            print(f"{src.name}: {out.cases} mutants: {out.refused} refused with one line, "
                  f"{out.reported} read and reported, {out.unchanged} read unchanged; "
                  f"tracebacks {len(out.tracebacks)}, hangs {len(out.hangs)}, "
                  f"silent data changes {len(out.silent)}")  # fmt: skip
            total.add(out)
        for src in sorted((ROOT / "fixtures" / "logs").glob("*.mcap")):
            # the same log as a writer without a data-section CRC would write it (mcap's own
            # Python writer, older bbs logs): only chunk CRCs and structure guard it
            plain = work / f"nocrc-{src.name}"
            plain.write_bytes(without_data_crc(src.read_bytes()))
            out = fuzz(plain, work, a.mutations // 2, a.seed)
            meta = sum(x.startswith("[metadata]") for x in out.silent)
            print(f"{plain.name} (no data-section CRC): {out.cases} mutants: {out.refused} "
                  f"refused, {out.reported} reported, {out.unchanged} unchanged; tracebacks "
                  f"{len(out.tracebacks)}, hangs {len(out.hangs)}, silent changes of messages "
                  f"{len(out.silent) - meta}, of metadata only {meta} (no CRC covers "
                  "metadata records without the data-section CRC)")  # fmt: skip
            nocrc.add(out)
        accepted, refused, sc_bad = scenario_fuzz(a.scenarios, rng)
        print(f"scenarios: {a.scenarios}: {accepted} accepted and simulated, {refused} refused "
              f"with one line; problems {len(sc_bad)}")  # fmt: skip
        n_opt, opt_bad = option_fuzz(a.options, rng, work)
        print(f"command-line options: {n_opt} runs; problems {len(opt_bad)}")
    problems = total.tracebacks + total.hangs + total.silent + cli_problems + sc_bad + opt_bad
    print(f"log commands on every tenth mutant (replay, doctor, recover): problems "
          f"{len(cli_problems)}")  # fmt: skip
    print(f"TOTAL: tracebacks {len(total.tracebacks) + sum('traceback' in p for p in cli_problems + sc_bad + opt_bad)}, "  # noqa: E501
          f"hangs {len(total.hangs) + sum(p.startswith('hang') for p in cli_problems + sc_bad + opt_bad)}, "  # noqa: E501
          f"silent data changes {len(total.silent)}; {time.perf_counter() - t0:.0f} s")
    meta = sum(x.startswith("[metadata]") for x in nocrc.silent)
    print(f"without the data-section CRC: tracebacks {len(nocrc.tracebacks)}, hangs "
          f"{len(nocrc.hangs)}, silent changes of messages {len(nocrc.silent) - meta}, of "
          f"metadata only {meta}")  # fmt: skip
    problems += nocrc.tracebacks + nocrc.hangs + [x for x in nocrc.silent if "[messages]" in x]
    for p in problems[:20]:
        print("  ", p[:2000])
    for p in [x for x in nocrc.silent if x.startswith("[metadata]")][:5]:
        print("   (metadata)", p[:300])
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main_())
