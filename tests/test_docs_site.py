"""The documentation site's build hooks: the CLI reference covers every verb and option the
parsers have, and the API pages show Sphinx roles as code."""

from __future__ import annotations

import argparse
import importlib.util
import re
from pathlib import Path
from types import ModuleType, SimpleNamespace

import pytest

from pcc_estimation.cli.main import build_parser

HOOKS = Path(__file__).resolve().parents[1] / "docs" / "hooks"


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"docs_hooks_{name}", HOOKS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _subcommands(parser: argparse.ArgumentParser, words: tuple[str, ...] = ()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*words, name), sub
                yield from _subcommands(sub, (*words, name))


@pytest.fixture(scope="module")
def cli_reference():
    return _load("cli_reference")


def test_every_verb_and_option_is_rendered(cli_reference):
    text = cli_reference.render_cli_reference()
    sections = dict(
        re.findall(r"^## pcc (.+?)\n(.*?)(?=^## pcc |\Z)", text, flags=re.MULTILINE | re.DOTALL)
    )
    verbs = list(_subcommands(build_parser()))
    assert {" ".join(words) for words, _ in verbs} == set(sections)
    assert {"import rosbag", "import table"} <= set(sections)
    assert text.startswith("## pcc\n") and "--debug" in text.split("## pcc ", 1)[0]
    for words, sub in verbs:
        body = sections[" ".join(words)]
        assert f"usage: pcc {' '.join(words)}" in body
        for action in sub._actions:
            if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
                continue
            for option in action.option_strings:
                assert f"<code>{option}" in body or f", {option}" in body, (words, option)


def test_help_texts_are_expanded_and_escaped(cli_reference):
    parser = argparse.ArgumentParser(prog="pcc")
    sub = parser.add_subparsers().add_parser("demo", help="a <demo> verb")
    sub.add_argument(
        "--rate", type=float, default=20.0, help="frame rate, Hz (default %(default)s)"
    )
    sub.add_argument("--cols", help="columns imu{i}_q* | mc_*")
    text = cli_reference.render_cli_reference(parser)
    assert "frame rate, Hz (default 20.0)" in text
    assert "imu{i}_q* | mc_*" in text  # inside raw HTML: Markdown leaves * and | alone
    assert "a &lt;demo&gt; verb" in text


def test_the_hook_fills_only_the_cli_page(cli_reference):
    page = SimpleNamespace(file=SimpleNamespace(src_uri="cli.md"))
    other = SimpleNamespace(file=SimpleNamespace(src_uri="index.md"))
    filled = cli_reference.on_page_markdown(f"# CLI\n\n{cli_reference.MARKER}\n", page=page)
    assert "## pcc simulate" in filled and cli_reference.MARKER not in filled
    assert cli_reference.on_page_markdown(cli_reference.MARKER, page=other) == cli_reference.MARKER
    with pytest.raises(ValueError, match="marker"):
        cli_reference.on_page_markdown("# CLI without the marker\n", page=page)


def test_sphinx_roles_become_code():
    pytest.importorskip("griffe")
    roles = _load("griffe_roles")
    text = "See :func:`~pcc_estimation.recording.read_recording`, :mod:`.so3` and :class:`Frame`."
    assert roles.strip_roles(text) == "See `read_recording`, `so3` and `Frame`."
