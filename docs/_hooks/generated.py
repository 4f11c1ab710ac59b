"""mkdocs hook: the reference pages that are generated from the code at build time, never copied.

A page holds a marker line ``<!-- generated: NAME -->``; this hook replaces it with

- ``cli``: every command, its usage and its options, walked from the argparse parser
  :func:`acrolearn.cli.app.make_parser`;
- ``database``: every table of the results database and its columns, read back from a database
  that :func:`acrolearn.store.schema.create_tables` makes in memory (DuckDB);
- ``benchmarks``: each script of ``benchmarks/`` with its docstring and the result files it wrote;
- ``study-lc30 ACTUATOR``: the final LC30 of every configuration of the simulation study, read
  from ``benchmarks/results/study-ACTUATOR.json`` (written by ``benchmarks/bench_study.py``);
- ``results-verdicts``: the claims' verdict counts of every folder ``results/simulation-*/``
  (:func:`acrolearn.report.results.render_markdown`);
- ``results-claims``: every claim and its verdict in each decision of each such folder
  (``claims-pilot.json``, ``claims-decided.json``), with what wrote it.

A folder that appears under ``results/`` shows up in the last two without editing a page.

The checkout's ``src`` goes first on ``sys.path``, so the site documents this checkout's code.
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "src"))

MARKER = re.compile(r"^<!-- generated: ([a-z0-9-]+)(?: ([a-z0-9-]+))? -->$", re.M)


# ----------------------------------------------------------------------------- cli
def _escape(text: str) -> str:
    return (text or "").replace("|", "\\|").replace("\n", " ").replace("<", "&lt;").replace(">", "&gt;")


def _option_row(action: argparse.Action) -> str | None:
    if action.help == argparse.SUPPRESS or isinstance(action, argparse._SubParsersAction):
        return None
    if action.option_strings:
        name = ", ".join(f"`{s}`" for s in action.option_strings)
        if action.nargs != 0:
            metavar = action.metavar or (action.dest.upper() if not action.choices else None)
            if action.choices:
                metavar = "{" + ",".join(map(str, action.choices)) + "}"
            name += f" `{metavar}`"
    else:
        name = f"`{action.metavar or action.dest}`"
        if action.choices and not action.metavar:
            name += " (" + ", ".join(f"`{c}`" for c in action.choices) + ")"
    default = ""
    if action.option_strings and action.default not in (None, False, argparse.SUPPRESS) and action.nargs != 0:
        default = f"`{action.default}`"
    return f"| {name} | {_escape(action.help)} | {default} |"


def _subparsers(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                yield name, helps.get(name), sub


def _cli_section(parser: argparse.ArgumentParser, help_line: str | None, level: int) -> list[str]:
    out = [f"{'#' * level} `{parser.prog}`", ""]
    if help_line:
        out += [help_line[0].upper() + help_line[1:] + ".", ""]
    if parser.description:
        out += [parser.description.strip(), ""]
    out += ["```text", parser.format_usage().strip(), "```", ""]
    rows = [r for r in map(_option_row, parser._actions) if r]
    if rows:
        out += ["| argument | meaning | default |", "|---|---|---|", *rows, ""]
    subs = list(_subparsers(parser))
    if subs:
        out += ["Commands: " + ", ".join(f"`{n}`" for n, _, _ in subs) + ".", ""]
    for _, help_line, sub in subs:
        out += _cli_section(sub, help_line, min(level + 1, 4))
    return out


def cli_reference() -> str:
    from acrolearn.cli.app import make_parser

    return "\n".join(_cli_section(make_parser(), None, 2))


# ----------------------------------------------------------------------------- database
def database_reference() -> str:
    import duckdb

    from acrolearn.store import schema

    con = duckdb.connect(":memory:")
    schema.create_tables(con)
    out = [f"Schema version `{schema.SCHEMA_VERSION}`, format `{schema.FORMAT}` (table `meta`).", ""]
    for table in schema.TABLES:
        cols = con.execute(f"DESCRIBE {table}").fetchall()
        timing = set(schema.TIMING_COLUMNS.get(table, ()))
        out += [f"### `{table}`", "", "| column | type | key | differs between identical runs |",
                "|---|---|---|---|"]
        for name, typ, _null, key, *_ in cols:
            out.append(f"| `{name}` | {typ} | {key or ''} | {'yes (timing)' if name in timing else ''} |")
        out.append("")
    con.close()
    return "\n".join(out)


# ----------------------------------------------------------------------------- benchmarks
def benchmarks_reference() -> str:
    out = []
    results = sorted(p.name for p in (ROOT / "benchmarks" / "results").glob("*.json"))
    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        if not doc:
            continue
        first, _, rest = doc.partition("\n")
        out += [f"## `benchmarks/{path.name}`", "", first, ""]
        body = rest.strip("\n")
        if body:
            out += ["```text", body, "```", ""]
        stem = path.stem.removeprefix("bench_")
        mine = [r for r in results if r.startswith(stem)]
        if mine:
            out += ["Committed results: " + ", ".join(f"`benchmarks/results/{r}`" for r in mine) + ".", ""]
    return "\n".join(out)


# ----------------------------------------------------------------------------- results
def study_lc30(actuator: str) -> str:
    import json

    data = json.loads((ROOT / "benchmarks" / "results" / f"study-{actuator}.json").read_text())
    out = ["| study | final LC30, mean ± σ over runs (runs) |", "|---|---|"]
    for study, configs in data["final_lc30"].items():
        cells = [f"{name} {mean:.2f} ± {std:.2f} ({n})" for name, (mean, std, n) in configs.items()]
        out.append(f"| {study} | {'; '.join(cells)} |")
    return "\n".join(out) + "\n"


def headline() -> str:
    import json

    data = json.loads((ROOT / "docs" / "assets" / "headline.json").read_text())
    out = [f"Drawn on {data['date'][:10]} (commit `{data['git_commit'][:12]}`), {data['machine']['cpus']} cores, "
           f"load {data['load_average_1min_before']} before and {data['load_average_1min_after']} after, "
           f"{data['wall_seconds']:.0f} s wall in all.", "",
           "| preset | runs x episodes | final LC30, mean ± σ | 95 % bootstrap interval of the mean | wall |",
           "|---|---|---|---|---|"]
    for name, r in data["presets"].items():
        ci = r["final_lc30_ci95_of_mean"]
        out.append(f"| `{name}` ({r['description']}) | {r['runs']} x {r['episodes']} of {r['episode_seconds']:g} s | "
                   f"{r['final_lc30_mean']:.3f} ± {r['final_lc30_std']:.3f} | "
                   f"{f'[{ci[0]:.3f}, {ci[1]:.3f}]' if ci else '—'} | {r['wall_seconds']:.0f} s |")
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- results/: the claims' verdicts
RESULTS = ROOT / "results"


def _decisions() -> list[tuple[str, str, dict]]:
    """(actuator, kind, claims-KIND.json) of every results/simulation-ACTUATOR/ folder, in order."""
    import json

    out = []
    for folder in sorted(p for p in RESULTS.glob("simulation-*") if p.is_dir()):
        for kind in ("pilot", "decided"):
            path = folder / f"claims-{kind}.json"
            if path.is_file():
                out.append((folder.name.removeprefix("simulation-"), kind, json.loads(path.read_text())))
    return out


def _runs(doc: dict) -> str:
    n = sorted(set(doc["runs_per_configuration"].values()))
    return str(n[0]) if len(n) == 1 else f"{n[0]}–{n[-1]}"


def results_verdicts() -> str:
    from acrolearn.report.results import render_markdown

    if not _decisions():
        return "*No `results/simulation-*/` folder holds a decision yet.*\n"
    return render_markdown(RESULTS).strip().split("\n\n")[-1] + "\n"  # the counts, after the LC30 table


def results_claims() -> str:
    decisions = _decisions()
    if not decisions:
        return "*No `results/simulation-*/` folder holds a decision yet.*\n"
    claims: dict[str, dict] = {}
    for _, _, doc in decisions:
        for c in doc["claims"]:
            claims.setdefault(c["id"], c)
    cols = [f"{act}, {kind} ({_runs(doc)} runs)" for act, kind, doc in decisions]
    out = ["| claim | section | the paper says | " + " | ".join(cols) + " |",
           "|---|---|---|" + "---|" * len(cols)]
    verdicts = [{c["id"]: c["verdict"] for c in doc["claims"]} for _, _, doc in decisions]
    for cid, c in claims.items():
        cells = [v.get(cid, "—") for v in verdicts]
        out.append(f"| `{cid}` | {_escape(c['section'])} | {_escape(c['statement'])} | " + " | ".join(cells) + " |")
    out.append("")
    for act, kind, doc in decisions:
        cc = doc.get("claims_commit") or {}
        wall = doc.get("wall_seconds")
        out.append(f"- `results/simulation-{act}/claims-{kind}.json`: acrolearn {doc['acrolearn_version']}, commit "
                   f"`{(doc['git_commit'] or '?')[:12]}`, claims file of commit `{(cc.get('commit') or '?')[:12]}`"
                   + (f", {wall:.0f} s wall" if wall else "") + ".")
    return "\n".join(out) + "\n"


GENERATORS = {"headline": headline, "cli": cli_reference, "database": database_reference,
              "benchmarks": benchmarks_reference, "study-lc30": study_lc30,
              "results-verdicts": results_verdicts, "results-claims": results_claims}


def on_page_markdown(markdown: str, page, config, files) -> str:
    def replace(m):
        if m.group(1) not in GENERATORS:
            raise ValueError(f"{page.file.src_uri}: unknown generated block {m.group(1)!r}; "
                             f"known: {', '.join(GENERATORS)}")
        return GENERATORS[m.group(1)](*(a for a in m.groups()[1:] if a))

    return MARKER.sub(replace, markdown)


ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|exc|obj|const):(<code>)")


def on_page_content(html: str, page, config, files) -> str:
    """The docstrings' reStructuredText roles (``:class:`Config```) as plain code, not role text."""
    return ROLE.sub(r"\1", html)



if __name__ == "__main__":  # print one block: python docs/_hooks/generated.py results-verdicts
    print(GENERATORS[sys.argv[1]](*sys.argv[2:]), end="")
