"""The reference pages that must not drift, written at every build (mkdocs-gen-files runs this file).

* ``reference/cli/gcs.md``, ``reference/cli/sim_vehicles.md``: every subcommand of ``gcs.cli.build_parser()``
  and ``sim_vehicles.cli.build_parser()``: a table of its arguments and its ``--help`` exactly as printed.
* ``reference/config.md``: every section and key of ``gcs.config.Config`` and
  ``sim_vehicles.config.EmulatorFileConfig`` (type, default, constraints, description), nested sections too.
* ``reference/messages.md``: the MQTT messages (``gcs.bridges.messages``), the same way.
* ``reference/exit-codes.md`` (hand-written) gets a generated section appended: every place in ``gcs/`` that
  ends a mission with an exit code; the build fails if the page's table leaves out a code the code defines.

Nothing here is committed output: the pages exist only inside the build.  The functions take the objects
they describe, so ``tests/integration/test_docs_site.py`` checks the built pages against the same parsers and models.
"""

from __future__ import annotations

import argparse
import ast
import enum
import json
import os
import re
import sys
import types
import typing
from collections.abc import Iterator
from pathlib import Path

from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
GENERATED = (
    '!!! info "Generated"\n'
    "    This page is generated at every build from {what}; edit the code, not the page.\n"
)


def cell(text: object) -> str:
    """Text for one Markdown table cell: pipes, angle brackets and emphasis characters escaped."""
    s = " ".join(str(text).split()).replace("\\", "\\\\").replace("|", "\\|").replace("*", "\\*")
    return s.replace("<", "&lt;").replace(">", "&gt;")


def code(text: object) -> str:
    """An inline code span (doubled backticks when the text holds one; a pipe in it does not split a cell)."""
    s = str(text)
    return f"`` {s} ``" if "`" in s else f"`{s}`"


# ----------------------------------------------------------------------------------------------- CLI
def subcommands(parser: argparse.ArgumentParser) -> Iterator[tuple[argparse.ArgumentParser, str]]:
    """(subparser, one-line help) of every subcommand, depth first, in the order they were added."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            for name, sub in action.choices.items():
                yield sub, helps.get(name, "")
                yield from subcommands(sub)


def option_rows(parser: argparse.ArgumentParser, keys: dict[tuple[str, str], str]) -> Iterator[str]:
    formatter = parser._get_formatter()
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            continue
        names = ", ".join(code(s) for s in a.option_strings) or code(a.dest)
        if a.nargs == 0:
            value = "flag" + (", repeatable" if isinstance(a, argparse._CountAction) else "")
        elif a.choices is not None:
            value = " \\| ".join(code(c) for c in a.choices)
        else:
            value = code(a.metavar or a.dest.upper())
        if isinstance(a, argparse._AppendAction):
            value += ", repeatable"
        default = a.default
        shown = "" if default in (None, argparse.SUPPRESS, False, []) or a.nargs == 0 else code(default)
        text = formatter._expand_help(a) if a.help and a.help != argparse.SUPPRESS else ""
        key = next((keys[(parser.prog, o)] for o in a.option_strings if (parser.prog, o) in keys), None)
        link = f"[{code(key)}](../config.md#{key_anchor(key)})" if key else ""
        yield f"| {names} | {value} | {shown} | {link} | {cell(text)} |"


def render_cli(parser: argparse.ArgumentParser, overview: str) -> str:
    """One page: the program's help, then per subcommand a table of its arguments and its verbatim help."""
    keys = {(prog, flag): key for prog, flag, key in overrides()}
    out = [
        f"# `{parser.prog}` command line",
        "",
        GENERATED.format(what=f"`{parser.prog}`'s argparse parser"),
        "",
        overview,
        "",
        "```text",
        parser.format_help().rstrip(),
        "```",
        "",
    ]
    for sub, summary in subcommands(parser):
        out += [f"## `{sub.prog}`", ""]
        if summary:
            out += [cell(summary[0].upper() + summary[1:]) + ".", ""]
        if sub.description and sub.description != summary:
            out += [cell(sub.description), ""]
        out += [
            "| argument | value | default | config key | meaning |",
            "|---|---|---|---|---|",
            *option_rows(sub, keys),
            "",
        ]
        out += [f'??? example "`{sub.prog} --help`"', "", "    ```text"]
        out += [f"    {line}".rstrip() for line in sub.format_help().rstrip().splitlines()]
        out += ["    ```", ""]
    return "\n".join(out)


# ------------------------------------------------------------------------------------- pydantic models
def type_name(ann: object) -> str:
    """A field's annotation in a config writer's words: ``float``, ``one of "a", "b"``, ``list of str``."""
    origin, args = typing.get_origin(ann), typing.get_args(ann)
    if origin is typing.Literal:
        return "one of " + ", ".join(json.dumps(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        parts = [type_name(a) for a in args if a is not type(None)]
        return " or ".join(parts) + (" (or unset)" if type(None) in args else "")
    if origin in (list, tuple, set, frozenset):
        return "list of " + ", ".join(type_name(a) for a in args if a is not Ellipsis)
    if origin is dict:
        return f"table {type_name(args[0])} → {type_name(args[1])}"
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return "table"
    if isinstance(ann, type) and issubclass(ann, enum.Enum):
        return "one of " + ", ".join(json.dumps(m.value) for m in ann)
    return getattr(ann, "__name__", str(ann))


CONSTRAINTS = (
    ("gt", ">"),
    ("ge", "≥"),
    ("lt", "<"),
    ("le", "≤"),
    ("multiple_of", "multiple of"),
    ("min_length", "length ≥"),
    ("max_length", "length ≤"),
)


def constraints(field: FieldInfo) -> str:
    found = []
    for m in field.metadata:
        for attr, word in CONSTRAINTS:
            value = getattr(m, attr, None)
            if value is not None:
                found.append(f"{word} {value:g}" if isinstance(value, float) else f"{word} {value}")
    return ", ".join(found)


def toml_value(value: object, none: str = "unset") -> str:
    if value is None:
        return none
    if isinstance(value, bool):
        return code("true" if value else "false")
    if isinstance(value, BaseModel):
        return "(section)"
    if isinstance(value, enum.Enum):
        value = value.value
    return code(json.dumps(value, ensure_ascii=False))


def default_of(field: FieldInfo, none: str = "unset") -> str:
    """The default as written in the file (``unset``: the key is simply left out), or ``required``."""
    if field.default is not PydanticUndefined:
        return toml_value(field.default, none)
    if field.default_factory is not None:
        return toml_value(field.default_factory(), none)
    return "required"


def submodel(ann: object) -> tuple[type[BaseModel], bool] | None:
    """(model, is_list) when a field holds a section (a model) or an array of tables (a list of models)."""
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann, False
    if typing.get_origin(ann) is list:
        (item,) = typing.get_args(ann)
        if isinstance(item, type) and issubclass(item, BaseModel):
            return item, True
    return None


def dotted_keys(model: type[BaseModel], prefix: str = "") -> Iterator[str]:
    """Every key of ``model`` as the reference writes it: ``gcs.failsafe.fence``, ``gcs.vehicles[].sysid``."""
    for name, field in model.model_fields.items():
        inner = submodel(field.annotation)
        if inner is None:
            yield prefix + name
        else:
            yield from dotted_keys(inner[0], f"{prefix}{name}{'[]' if inner[1] else ''}.")


def doc_of(model: type[BaseModel]) -> str:
    doc = model.__doc__ or ""
    if doc.startswith("A base class for creating Pydantic models"):  # BaseModel's own: the model has none
        return ""
    doc = re.sub(r":(?:class|mod|func|data|attr|meth):`~?([^`]+)`", r"`\1`", doc.strip())
    return "\n".join(line.strip() for line in doc.replace("``", "`").splitlines())


def model_sections(
    model: type[BaseModel], prefix: str, flags: dict[str, list[str]], level: int = 2, title: str | None = None
) -> Iterator[str]:
    """A heading per (sub)section, a table of its plain keys, then its own subsections, depth first."""
    heading = title or f"`[{prefix.rstrip('.')}]`"
    yield f"{'#' * level} {heading}"
    yield ""
    if doc_of(model):
        yield doc_of(model)
        yield ""
    rows, nested = [], []
    for name, field in model.model_fields.items():
        inner = submodel(field.annotation)
        if inner is not None:
            nested.append((name, inner))
            continue
        key = prefix + name
        via = ", ".join(code(f) for f in flags.get(key, []))
        rows.append(
            f'| <a id="{key_anchor(key)}"></a>{code(key)} | {cell(type_name(field.annotation))} | '
            f"{default_of(field)} | {cell(constraints(field))} | {cell(field.description or '')} | "
            f"{via} |"
        )
    if rows:
        yield "| key | type | default | constraints | description | flags |"
        yield "|---|---|---|---|---|---|"
        yield from rows
        yield ""
    for name, (sub, is_list) in nested:
        sub_prefix = f"{prefix}{name}{'[]' if is_list else ''}."
        sub_title = f"`[[{prefix}{name}]]` (an array of tables)" if is_list else None
        yield from model_sections(sub, sub_prefix, flags, min(level + 1, 4), sub_title)


def message_sections(module: types.ModuleType) -> Iterator[str]:
    """Every message model of ``gcs.bridges.messages`` with its fields (flattened: one table per model)."""
    for name, obj in vars(module).items():
        if isinstance(obj, type) and issubclass(obj, BaseModel) and obj.__module__ == module.__name__:
            yield f"## `{name}`"
            yield ""
            if doc_of(obj):
                yield doc_of(obj)
                yield ""
            yield "| field | type | default | constraints | description |"
            yield "|---|---|---|---|---|"
            for fname, field in obj.model_fields.items():
                yield (
                    f"| {code(fname)} | {cell(type_name(field.annotation))} | "
                    f"{default_of(field, code('null'))} | {cell(constraints(field))} | "
                    f"{cell(field.description or '')} |"
                )
            yield ""


# --------------------------------------------------------------------------------------- config page
def overrides() -> list[tuple[str, str, str]]:
    """(subcommand, flag, config key) for every flag that sets a config key: from the commands' own override
    tables (``gcs simulate``, ``gcs serve`` and ``gcs demo``), and for the others from their help texts, which
    name the key they set in brackets: ``--targets ... (targets.count)``."""
    from gcs.cli import SIMULATE_OVERRIDES, build_parser
    from gcs.config import Config
    from gcs.serve_args import SERVE_OVERRIDES
    from sim_vehicles.cli import build_parser as emulator_parser
    from sim_vehicles.config import EmulatorFileConfig

    found = [("gcs simulate", f"--{d.replace('_', '-')}", k) for d, k in SIMULATE_OVERRIDES.items()]
    found += [
        (prog, f"--{d.replace('_', '-')}", k)
        for prog in ("gcs serve", "gcs demo")
        for d, k in SERVE_OVERRIDES.items()
    ]
    known = set(dotted_keys(Config)) | set(dotted_keys(EmulatorFileConfig))
    for parser in (build_parser(), emulator_parser()):
        for sub, _ in subcommands(parser):
            if sub.prog in ("gcs simulate", "gcs serve", "gcs demo"):
                continue
            for a in sub._actions:
                for key in re.findall(r"\(([a-z_]+(?:\.[a-z_]+)+)[;)]", a.help or ""):
                    if key in known and a.option_strings:
                        found.append((sub.prog, a.option_strings[-1], key))
    return found


def key_anchor(key: str) -> str:
    """The anchor of a key's row in the config reference: the dotted key (``gcs.vehicles.sysid``: no [])."""
    return key.replace("[]", "")


def render_config() -> str:
    from gcs.config import Config
    from sim_vehicles.config import EmulatorFileConfig
    from vehicles.core.config import SharedConfig

    flags: dict[str, list[str]] = {}
    for prog, flag, key in overrides():
        flags.setdefault(key, []).append(f"{prog} {flag}")
    out = [
        (REPO / "docs" / "reference" / "_config_intro.md").read_text().rstrip(),
        "",
        GENERATED.format(
            what="the pydantic models `gcs.config.Config` and `sim_vehicles.config.EmulatorFileConfig`"
        ),
        "",
    ]
    shared = SharedConfig.model_fields
    groups = (
        ("Shared sections: read by both programs", SharedConfig, list(shared)),
        ("The ground station's sections", Config, [n for n in Config.model_fields if n not in shared]),
        (
            "The emulator's section",
            EmulatorFileConfig,
            [n for n in EmulatorFileConfig.model_fields if n not in shared],
        ),
    )
    for title, root, names in groups:
        out += [f"## {title}", ""]
        for name in names:
            section = root.model_fields[name].annotation
            out += list(model_sections(section, f"{name}.", flags, level=3))
    out.append((REPO / "docs" / "reference" / "_config_defaults.md").read_text())  # the files, as snippets
    return "\n".join(out)


# ---------------------------------------------------------------------------------------- exit codes
def exit_constants() -> dict[str, int]:
    from gcs.mission import outcome
    from vehicles import exit_status

    return {
        name: value
        for module in (outcome, exit_status)
        for name, value in vars(module).items()
        if name.startswith("EXIT_") and isinstance(value, int)
    }


def exit_sites(root: Path = REPO / "gcs") -> Iterator[tuple[str, str, str, str]]:
    """(constant, file, function, reason) wherever a ``MissionAbort``/``Outcome`` or an ending's
    ``code, reason = EXIT_..., ...`` names an exit code."""
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        funcs = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]

        def where(node: ast.AST) -> str:
            inside = [f for f in funcs if f.lineno <= node.lineno <= (f.end_lineno or f.lineno)]  # noqa: B023 - called in this iteration
            return max(inside, key=lambda f: f.lineno).name if inside else "(module)"

        for node in ast.walk(tree):
            pair = None
            if (
                isinstance(node, ast.Call)
                and len(node.args) >= 2
                and getattr(node.func, "id", None) in ("MissionAbort", "Outcome")
            ):
                pair = node.args[0], node.args[1]
            elif (
                isinstance(node, ast.Assign)
                and isinstance(node.value, ast.Tuple)
                and len(node.value.elts) == 2
            ):
                pair = node.value.elts[0], node.value.elts[1]
            if pair and isinstance(pair[0], ast.Name) and pair[0].id.startswith("EXIT_"):
                yield pair[0].id, str(path.relative_to(REPO)), where(node), ast.unparse(pair[1])


def render_exit_sites(page: str) -> str:
    from mkdocs.exceptions import PluginError

    codes = exit_constants()
    listed = {int(n) for n in re.findall(r"^\| \*\*(\d+)\*\* \|", page, re.MULTILINE)}
    missing = sorted(set(codes.values()) - listed)
    if missing:  # fails the build: a code the code defines and the page does not explain
        raise PluginError(
            f"docs/reference/exit-codes.md: its table leaves out exit code(s) {missing} "
            f"({', '.join(k for k, v in codes.items() if v in missing)}): add a row for each"
        )
    rows = sorted(exit_sites(), key=lambda s: (codes.get(s[0], 999), s[1], s[2]))
    what = (
        "the code: every `MissionAbort(...)`, `Outcome(...)` and ending that names an `EXIT_` constant "
        "in `gcs/`"
    )
    out = [
        "",
        "## Where each code is set",
        "",
        GENERATED.format(what=what),
        "",
        "| code | constant | where | reason (as the code writes it) |",
        "|---|---|---|---|",
    ]
    for const, path, func, reason in rows:
        short = reason if len(reason) <= 160 else reason[:157] + "..."
        value = codes.get(const, "?")
        out.append(f"| {value} | {code(const)} | {code(path)}: {code(func)} | {code(short)} |")
    by_value = sorted(codes.items(), key=lambda kv: kv[1])
    out += [
        "",
        "Constants: "
        + ", ".join(f"{code(k)} = {v}" for k, v in by_value)
        + " (`gcs/mission/outcome.py`, `vehicles/exit_status.py`).",
        "",
    ]
    return "\n".join(out)


# -------------------------------------------------------------------------------------------- build
CLI_OVERVIEW = {
    "gcs": "The ground station: the offline simulator and experiments, the live `serve` and `demo`, "
    "`evaluate` and `replay` of a recorded mission, and signing keys. A refused argument or config is "
    "one line on stderr and exit status 2 before anything runs ([exit codes](../exit-codes.md)).",
    "sim_vehicles": "The emulator: a fleet of emulated autopilots (`spawn`), a camera beside real autopilots "
    "(`camera`) and a link-impairment proxy (`proxy`). A refused argument or config is one "
    "line on stderr and exit status 2 before any socket is opened.",
}


def write_pages() -> None:
    import mkdocs_gen_files

    os.environ["COLUMNS"] = "110"  # argparse wraps its help to the terminal: one width for every build
    from gcs.bridges import messages
    from gcs.cli import build_parser
    from sim_vehicles.cli import build_parser as emulator_parser

    for parser in (build_parser(), emulator_parser()):
        with mkdocs_gen_files.open(f"reference/cli/{parser.prog}.md", "w") as f:
            f.write(render_cli(parser, CLI_OVERVIEW[parser.prog]))
    with mkdocs_gen_files.open("reference/config.md", "w") as f:
        f.write(render_config())
    with mkdocs_gen_files.open("reference/messages.md", "w") as f:
        intro = (REPO / "docs" / "reference" / "_messages_intro.md").read_text().rstrip()
        what = "the pydantic models of `gcs.bridges.messages`"
        f.write("\n".join([intro, "", GENERATED.format(what=what), "", *message_sections(messages)]))
    page = (REPO / "docs" / "reference" / "exit-codes.md").read_text()
    with mkdocs_gen_files.open("reference/exit-codes.md", "a") as f:
        f.write(render_exit_sites(page))


if __name__ == "<run_path>":  # run by mkdocs-gen-files (runpy.run_path); importing this module writes nothing
    write_pages()
