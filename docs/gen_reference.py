"""Reference pages generated from the code at every docs build (mkdocs-gen-files).

- ``reference/cli.md``: every command and option of ``flatmpc``, read from its argparse
  parser (the same text ``--help`` prints);
- ``reference/scenario-keys.md``: every key of a scenario file, its type, default and
  meaning, read from the settings dataclasses (their fields and numpydoc docstrings) and
  :data:`flatmpc.formats.scenario_file.TOML_ONLY_KEYS`.

A key or option without a description fails the build (``UndocumentedError``), so a new
one cannot be added without saying what it does.
"""

from __future__ import annotations

import argparse
import dataclasses
import textwrap

import mkdocs_gen_files
from griffe import Docstring

from flatmpc.cli import _parser
from flatmpc.formats.scenario_file import TOML_ONLY_KEYS, scenario_tables


class UndocumentedError(RuntimeError):
    """A CLI option or scenario key has no description."""


def _cell(text: str) -> str:
    """One Markdown table cell: one line, pipes escaped."""
    text = " ".join(str(text).split()).replace("|", "\\|")
    return text.replace("[", "\\[").replace("]", "\\]")      # not a Markdown link


# --------------------------------------------------------------------------- the CLI
def _subcommands(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def _option_rows(p: argparse.ArgumentParser, where: str) -> list[str]:
    rows = []
    for a in p._actions:
        if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        names = ", ".join(f"`{s}`" for s in a.option_strings) or f"`{a.metavar or a.dest}`"
        if a.help == argparse.SUPPRESS:
            continue
        if a.help is None:
            raise UndocumentedError(f"{where} {names}: no help text")
        default = ("" if a.default in (None, argparse.SUPPRESS, False) or a.option_strings == []
                   else f"`{a.default}`")
        choices = f" One of {', '.join(f'`{c}`' for c in a.choices)}." if a.choices else ""
        help_ = a.help % {"default": a.default, "prog": p.prog} if "%" in a.help else a.help
        rows.append(f"| {names} | {_cell(help_ + choices)} | {default} |")
    return rows


def cli_page() -> str:
    top = _parser()
    out = ["# Command line", "",
           "Generated from `flatmpc`'s own parser at every build of these pages; "
           "`flatmpc COMMAND --help` prints the same.", "",
           "Every command exits 0 on success and 2 with a one-line message (no traceback) "
           "on bad input or an infeasible mission. Wind is given as components `dx,dy` "
           "(m/s toward north and east) or as `SPEED@FROM_DEG`, the speed and the direction "
           "it blows **from** (`5@90` is 5 m/s from the east, i.e. `0,-5`). What the JSON "
           "outputs hold: [Command-line outputs](cli-outputs.md).", ""]
    for name, sp in _subcommands(top).items():
        out += [f"## `flatmpc {name}`", ""]
        if sp.description:
            out += [textwrap.dedent(sp.description).strip(), ""]
        usage = sp.format_usage().replace("usage: ", "").strip()
        out += ["```text", usage, "```", ""]
        rows = _option_rows(sp, f"flatmpc {name}")
        if rows:
            out += ["| option | meaning | default |", "|---|---|---|", *rows, ""]
    return "\n".join(out)


# --------------------------------------------------------------------------- scenario keys
def _field_docs(cls: type) -> dict[str, tuple[str, str]]:
    """``field -> (type, description)`` from the class's numpydoc Attributes/Parameters."""
    docs: dict[str, tuple[str, str]] = {}
    for sec in Docstring(cls.__doc__ or "", lineno=1).parse("numpy"):
        if sec.kind.value in ("attributes", "parameters"):
            for a in sec.value:
                for n in a.name.split(","):
                    docs[n.strip()] = (str(a.annotation or ""), a.description)
    return docs


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        return f"`{f.default!r}`"
    if f.default_factory is not dataclasses.MISSING:            # type: ignore[misc]
        return f"`{f.default_factory()!r}`"                    # type: ignore[misc]
    return "required"


def scenario_keys_page() -> str:
    out = ["# Scenario keys", "",
           "Every key a scenario file (TOML) accepts, generated from the settings "
           "dataclasses at every build of these pages. An unknown key is an error that "
           "names it. Units are SI; angles inside the settings are radians unless the key "
           "says `_deg`. How to write a scenario: [Scenario files](../how-to/scenario-files.md).",
           ""]
    for table, (keys, cls) in scenario_tables().items():
        head = f"[[{table}]]" if table == "events" else f"[{table}]"
        out += [f"## `{head}`", ""]
        fdocs = _field_docs(cls) if cls is not None else {}
        fields = {f.name: f for f in dataclasses.fields(cls)} if cls is not None else {}
        out += ["| key | type | default | meaning |", "|---|---|---|---|"]
        for k in sorted(keys, key=str.lower):
            full = f"{table}.{k}"
            if full in TOML_ONLY_KEYS:
                typ, desc = TOML_ONLY_KEYS[full]
                default = ""
            elif k in fdocs and k in fields:
                typ, desc = fdocs[k]
                default = _default(fields[k])
            else:
                raise UndocumentedError(f"scenario key {full}: not described (a field of "
                                        f"{getattr(cls, '__name__', '?')} without an entry in its "
                                        f"docstring, or missing from TOML_ONLY_KEYS)")
            out.append(f"| `{k}` | {_cell(typ)} | {_cell(default)} | {_cell(desc)} |")
        out.append("")
    return "\n".join(out)


with mkdocs_gen_files.open("reference/cli.md", "w") as fh:
    fh.write(cli_page())
with mkdocs_gen_files.open("reference/scenario-keys.md", "w") as fh:
    fh.write(scenario_keys_page())
