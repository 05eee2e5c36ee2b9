"""``bbs policies``: the fusion policies available, one line each."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from ..policies import available, get_policy
from ..policies.check import CORE_LAWS, check_policy
from ..policies.registry import format_param
from . import main
from .output import dump_json, format_option, output_option, text_table, write_table


@main.command("policies")
@click.option(
    "--check",
    "check",
    metavar="P",
    default=None,
    help="Check policy P (a name or module:function) against the fusion laws instead.",
)
@click.option("--cases", type=click.IntRange(1, 100_000), default=500, show_default=True,
              help="With --check: generated live sets.")  # fmt: skip
@click.option("--seed", type=int, default=0, show_default=True, help="With --check: RNG seed.")
@format_option()
@output_option()
def policies_cmd(check: str | None, cases: int, seed: int, fmt: str, output: Path | None) -> None:
    """List the fusion policies (built-in and from the bbs_replay.policies entry points), or
    check one against the fusion laws (--check P; exit status 1 if a law of any fusion
    fails: answers, deterministic, idle_when_empty, bounded)."""
    if check is not None:
        _check(check, cases, seed, fmt, output)
        return
    rows = [
        {
            "name": p.name,
            "summary": p.summary,
            "live_rule": p.live_rule,
            "supersede": "run" if p.supersede is None else ("on" if p.supersede else "off"),
            "params": ",".join(f"{q.key}={format_param(q, q.default)}" for q in p.params),
            "attribution": p.attributes.name,
        }
        for p in available()
    ]
    if fmt == "json":
        dump_json({"policies": rows}, output)
    elif fmt == "text":
        table = [[r["name"] + (f":{r['params']}" if r["params"] else ""), r["summary"]]
                 for r in rows]  # fmt: skip
        click.echo(text_table(table, ["policy", "rule"]))
    else:
        write_table(rows, fmt, output)


def _check(spec: str, cases: int, seed: int, fmt: str, output: Path | None) -> None:
    pol = get_policy(spec)
    results = check_policy(pol, cases=cases, seed=seed)
    rows: list[dict[str, Any]] = [
        {"law": r.law, "core": r.law in CORE_LAWS, "holds": r.holds, "cases": r.cases,
         "counterexample": r.counterexample}
        for r in results
    ]  # fmt: skip
    if fmt == "json":
        dump_json({"policy": pol.name, "cases": cases, "seed": seed, "laws": rows}, output)
    elif fmt == "text":
        table = [[r["law"], "yes" if r["holds"] else "NO", str(r["cases"]),
                  (r["counterexample"] or "")[:60]] for r in rows]  # fmt: skip
        click.echo(f"policy {pol.name!r} on {cases} generated live sets (seed {seed}):")
        click.echo(text_table(table, ["law", "holds", "cases", "first counterexample"]))
        for r in rows:
            if r["counterexample"]:
                click.echo(f"{r['law']}: {r['counterexample']}")
        click.echo("(the seed's rules bounded_by_counted, override and zero_priority_only_alone "
                   "are not laws of every fusion)")  # fmt: skip
    else:
        write_table(rows, fmt, output)
    if not all(r["holds"] for r in rows if r["core"]):
        raise SystemExit(1)
