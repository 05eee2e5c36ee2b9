"""The replayer: re-fuse a log's votes under another policy and compare with the live run.

Replay is **open-loop**: the logged votes were cast while the robot followed the *live*
outputs, so a replayed output says what the effector would have commanded at that instant
given those votes, not where the robot would have gone.

One module per job: ``whatif`` (changes to the vote stream), ``prepare`` (the log as
grouped columns), ``generic`` and ``batch`` (the two engines, same bits), ``engine`` (the one
place that chooses between them), ``compare`` (against the live outputs).
"""

from .batch import BLOCK_TICKS, fuse_slots
from .compare import OPEN_LOOP_NOTE, compare, outputs_frame, series
from .engine import Engine, replay_effector, replay_log, replay_prepared, uses_batch
from .generic import Tick, generic_ticks
from .prepare import EffectorEnv, Prepared, Ticks, VoteArrays, effector_env, prepare, slot_table
from .result import Replayed
from .whatif import WhatIf, WhatIfError

__all__ = [
    "BLOCK_TICKS",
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
    "fuse_slots",
    "generic_ticks",
    "outputs_frame",
    "prepare",
    "replay_effector",
    "replay_log",
    "replay_prepared",
    "series",
    "slot_table",
    "uses_batch",
]
