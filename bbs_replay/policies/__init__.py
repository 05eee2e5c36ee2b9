"""Fusion policies: one object per policy (:class:`Policy`), a registry, the built-ins.

    from bbs_replay.policies import get_policy, available
    get_policy("weighted").run(live, ctx)

Importing this package registers the built-ins (``builtin.py``), as Gymnasium registers its
environments; installed packages add theirs through the ``bbs_replay.policies`` entry point
group, and a user names their own as ``module:function``.
"""

from . import builtin as builtin
from .attribution import GENERIC, Attribution, Shares
from .base import LiveRule, Policy, run_policy
from .registry import ENTRY_POINT_GROUP, available, get_policy, logged_policy, policy, register

__all__ = [
    "ENTRY_POINT_GROUP",
    "GENERIC",
    "Attribution",
    "LiveRule",
    "Policy",
    "Shares",
    "available",
    "get_policy",
    "logged_policy",
    "policy",
    "register",
    "run_policy",
]
