"""The replayer: re-fuse a log's votes under another policy and compare with the live run.

Replay is **open-loop**: the logged votes were cast while the robot followed the *live*
outputs, so a replayed output says what the effector would have commanded at that instant
given those votes, not where the robot would have gone.

One module per job: ``whatif`` (changes to the vote stream), ``prepare`` (the log as
grouped columns), ``generic`` and ``batch`` (the two engines, same bits), ``engine`` (the one
place that chooses between them), ``compare`` (against the live outputs).
"""

from .batch import BLOCK_TICKS, fuse_table, live_table
from .compare import OPEN_LOOP_NOTE, compare, outputs_frame, series
from .engine import ENGINES, Engine, replay_effector, replay_log, replay_prepared, uses_batch
from .generic import Tick, generic_ticks, replay_generic, replay_live
from .prepare import EffectorEnv, Prepared, Ticks, VoteArrays, effector_env, prepare, slot_table
from .result import Replayed
from .whatif import WhatIf, WhatIfError

__all__ = [
    "BLOCK_TICKS",
    "ENGINES",
    "OPEN_LOOP_NOTE",
    "EffectorEnv",
    "Engine",
    "Prepared",
    "Replayed",
    "Tick",
    "Ticks",
    "VoteArrays",
    "WhatIf",
    "WhatIfError",
    "compare",
    "effector_env",
    "fuse_table",
    "generic_ticks",
    "live_table",
    "outputs_frame",
    "prepare",
    "replay_effector",
    "replay_generic",
    "replay_live",
    "replay_log",
    "replay_prepared",
    "series",
    "slot_table",
    "uses_batch",
]
