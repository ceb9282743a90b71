"""The user guide builds as a site in strict mode, and its generated reference leaves nothing out.

One build per module (``mkdocs build --strict`` into a temporary directory, as ``make docs`` runs it): any
warning -- a broken link or anchor, a page outside the nav, a docstring mkdocstrings cannot read, an exit
code the exit-code page's table leaves out -- fails it.  Then the built pages are read as a browser shows
them (tags stripped, entities decoded) and checked against the code itself, walked here independently of the
generator: every option string of every subcommand of ``gcs`` and ``sim_vehicles`` is in the table of that
subcommand's section of the command-line reference, every key of both config models (dotted,
``gcs.failsafe.firmware_limits``) is in the config reference, every exit-code constant in the exit-code page,
every field of every MQTT message in the message reference.
"""

from __future__ import annotations

import argparse
import html
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pydantic import BaseModel

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
BUILD_TIMEOUT_S = 300  # the build takes about 10 s; generous for a loaded machine


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "DISABLE_MKDOCS_2_WARNING": "true"}
    began = time.monotonic()
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--config-file",
            str(ROOT / "mkdocs.yml"),
            "--site-dir",
            str(out),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=BUILD_TIMEOUT_S,
        stdin=subprocess.DEVNULL,
        check=False,
    )
    assert done.returncode == 0, f"mkdocs build --strict failed:\n{done.stdout}\n{done.stderr}"
    print(f"site built in {time.monotonic() - began:.1f} s")
    return out


def page(site: Path, path: str) -> str:
    built = site / path / "index.html"
    assert built.is_file(), f"{path}: not built"
    return built.read_text(encoding="utf-8")


def text_of(markup: str) -> str:
    """What a reader sees: tags stripped, entities decoded (a highlighted flag is split over spans)."""
    return html.unescape(re.sub(r"<[^>]+>", "", markup))


def section(markup: str, anchor: str, table: bool = False) -> str:
    """The text from the heading with ``id=anchor`` to the next heading of the same level (``table``: only
    the first table in it, so that a flag is found in the reference's table, not only in the ``--help``)."""
    m = re.search(rf'<h([1-6]) id="{re.escape(anchor)}"', markup)
    assert m, f"no heading #{anchor}"
    end = re.search(rf"<h{m.group(1)}[ >]", markup[m.end() :])
    part = markup[m.start() : m.end() + end.start() if end else len(markup)]
    if table:
        t = re.search(r"<table.*?</table>", part, re.DOTALL)
        assert t, f"#{anchor}: no table"
        part = t.group(0)
    return text_of(part)


def subparsers(parser: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield sub
                yield from subparsers(sub)


def dotted(model: type[BaseModel], prefix: str = "") -> Iterator[str]:
    """Every key of a config model, nested sections and arrays of tables (``gcs.vehicles[].sysid``) too."""
    for name, field in model.model_fields.items():
        ann = field.annotation
        items = getattr(ann, "__args__", ()) if getattr(ann, "__origin__", None) is list else ()
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            yield from dotted(ann, f"{prefix}{name}.")
        elif len(items) == 1 and isinstance(items[0], type) and issubclass(items[0], BaseModel):
            yield from dotted(items[0], f"{prefix}{name}[].")
        else:
            yield prefix + name


def test_the_site_builds_in_strict_mode_with_every_page(site: Path) -> None:
    assert (site / "index.html").is_file()
    sources = [p for p in (ROOT / "docs").rglob("*.md") if not p.name.startswith("_")]
    assert len(sources) > 30
    for src in sources:
        rel = src.relative_to(ROOT / "docs").with_suffix("")
        home = rel.name == "index" and rel.parent == Path(".")
        built = site / ("index.html" if home else rel / "index.html")
        assert built.is_file(), f"docs/{src.relative_to(ROOT / 'docs')} was not built"
    for generated in (
        "reference/cli/gcs",
        "reference/cli/sim_vehicles",
        "reference/config",
        "reference/messages",
    ):
        assert "This page is generated at every build" in text_of(page(site, generated))
    assert not list(site.rglob("gen_reference.py")), "the generator is not part of the site"


@pytest.mark.parametrize("program", ["gcs", "sim_vehicles"])
def test_every_flag_of_every_subcommand_is_in_the_cli_reference(site: Path, program: str) -> None:
    from gcs.cli import build_parser as gcs_parser
    from sim_vehicles.cli import build_parser as emulator_parser

    parser = {"gcs": gcs_parser, "sim_vehicles": emulator_parser}[program]()
    markup = page(site, f"reference/cli/{program}")
    missing, count = [], 0
    for sub in subparsers(parser):
        anchor = sub.prog.replace(" ", "-").lower()  # the heading `gcs serve` -> #gcs-serve
        shown = section(markup, anchor, table=True)
        for action in sub._actions:
            for option in action.option_strings:
                count += 1
                if not re.search(rf"(?<![\w-]){re.escape(option)}(?![\w-])", shown):
                    missing.append(f"{sub.prog} {option}")
    assert count > (100 if program == "gcs" else 50)
    assert not missing, f"flags missing from reference/cli/{program}: {missing}"


def test_every_config_key_is_in_the_config_reference(site: Path) -> None:
    from gcs.config import Config
    from sim_vehicles.config import EmulatorFileConfig

    shown = text_of(page(site, "reference/config"))
    keys = sorted(set(dotted(Config)) | set(dotted(EmulatorFileConfig)))
    assert {
        "gcs.failsafe.firmware_limits",
        "gcs.speeds.deadline_factor",
        "gcs.bridges.mqtt",
        "gcs.signing.key_file",
        "gcs.vehicles[].sysid",
        "vehicle_model.kind",
        "emulator.world_hz",
    } <= set(keys)
    missing = [k for k in keys if not re.search(rf"(?<![\w.\[\]]){re.escape(k)}(?![\w.\[])", shown)]
    assert not missing, f"config keys missing from reference/config: {missing}"
    sections = {k.rsplit(".", 1)[0].replace("[]", "") for k in keys}
    headings = set(re.findall(r"\[\[?([a-z_.]+)\]\]?", shown))
    assert sections <= headings, f"sections without a heading: {sorted(sections - headings)}"
    assert "[gcs]" in shown and "lat = 47.397742" in shown, "the embedded defaults are included"


def test_every_exit_code_and_message_field_is_in_the_reference(site: Path) -> None:
    from gcs.bridges import messages
    from gcs.mission import outcome

    codes = {name: v for name, v in vars(outcome).items() if name.startswith("EXIT_") and isinstance(v, int)}
    shown = text_of(page(site, "reference/exit-codes"))
    for name, value in codes.items():
        assert name in shown and re.search(rf"^\s*{value}\s*$", shown, re.MULTILINE), f"{name} = {value}"
    shown = page(site, "reference/messages")
    for name, model in vars(messages).items():
        if isinstance(model, type) and issubclass(model, BaseModel) and model.__module__ == messages.__name__:
            fields = section(shown, name.lower(), table=True)
            missing = [f for f in model.model_fields if f not in fields]
            assert not missing, f"{name}: fields missing from reference/messages: {missing}"
