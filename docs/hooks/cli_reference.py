"""MkDocs hook: the CLI reference page, rendered from the ``pcc`` argument parser at build time.

``docs/cli.md`` holds the marker below; every build replaces it with each verb's usage,
description, arguments (grouped as ``--help`` groups them) and epilog, as the parser built by
``pcc_estimation.cli.main.build_parser`` says them, so the page cannot go stale.
:func:`render_cli_reference` needs no MkDocs (the test calls it directly).
"""

from __future__ import annotations

import argparse
import html
from collections.abc import Iterator
from typing import Any

#: Where in ``cli.md`` the rendered reference goes.
MARKER = "<!-- pcc-cli-reference -->"
#: Page (relative to docs/) that carries the marker.
PAGE = "cli.md"
#: Line width of the rendered usage lines: fixed, so the page does not depend on the terminal.
WIDTH = 100


def _verbs(
    parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
) -> Iterator[tuple[tuple[str, ...], str, argparse.ArgumentParser]]:
    """Every sub-command, depth first, with its words after ``pcc`` and its one-line help."""
    for action in parser._actions:
        if not isinstance(action, argparse._SubParsersAction):
            continue
        helps = {a.dest: a.help or "" for a in action._choices_actions}
        seen: set[int] = set()
        for name, sub in action.choices.items():
            if id(sub) in seen:  # an alias of a verb already listed
                continue
            seen.add(id(sub))
            words = (*path, name)
            yield words, helps.get(name, ""), sub
            yield from _verbs(sub, words)


def _formatter(parser: argparse.ArgumentParser) -> argparse.HelpFormatter:
    return parser.formatter_class(prog=parser.prog, width=WIDTH)


def _usage(parser: argparse.ArgumentParser) -> str:
    formatter = _formatter(parser)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    return formatter.format_help().strip()


def _help(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    # The parser's own formatter expands %(default)s and friends and adds whatever its class
    # adds (ArgumentDefaultsHelpFormatter's defaults): the text --help prints, unwrapped.
    if not action.help:
        return ""
    return " ".join(_formatter(parser)._expand_help(action).split())


def _invocation(action: argparse.Action) -> str:
    if not action.option_strings:
        return action.metavar if isinstance(action.metavar, str) else action.dest
    if action.nargs == 0:
        return ", ".join(action.option_strings)
    formatter = argparse.HelpFormatter(prog="pcc")
    args = formatter._format_args(action, formatter._get_default_metavar_for_optional(action))
    return ", ".join(f"{opt} {args}" for opt in action.option_strings)


def _table(parser: argparse.ArgumentParser, actions: list[argparse.Action]) -> str:
    # Raw HTML, every cell escaped: help texts hold *, _, | and < that Markdown would read.
    rows = "".join(
        f"<tr><td><code>{html.escape(_invocation(a))}</code></td>"
        f"<td>{html.escape(_help(parser, a))}</td></tr>"
        for a in actions
    )
    return f"<table>\n<tr><th>argument</th><th>meaning</th></tr>\n{rows}\n</table>"


def _text(parser: argparse.ArgumentParser, text: str) -> str:
    if "%(prog)" in text:
        text = text % {"prog": parser.prog}
    if issubclass(parser.formatter_class, argparse.RawDescriptionHelpFormatter) and "\n" in text:
        return f"```text\n{text.strip()}\n```"
    # Raw HTML, so Markdown neither re-escapes the entities nor reads * and _ as emphasis.
    return f"<p>{html.escape(' '.join(text.split()))}</p>"


def _verb_section(words: tuple[str, ...], summary: str, parser: argparse.ArgumentParser) -> str:
    parts = [f"## {' '.join(('pcc', *words))}", ""]
    if summary:
        parts += [f"<p><em>{html.escape(summary)}</em></p>", ""]
    parts += ["```text", _usage(parser), "```", ""]
    if parser.description:
        parts += [_text(parser, parser.description), ""]
    for group in parser._action_groups:
        actions = [
            a
            for a in group._group_actions
            if a.help is not argparse.SUPPRESS
            and not isinstance(a, argparse._SubParsersAction | argparse._HelpAction)
        ]
        if actions:
            title = html.escape(group.title or "arguments")
            parts += [f"<p><strong>{title}</strong></p>", "", _table(parser, actions), ""]
    if parser.epilog:
        parts += [_text(parser, parser.epilog), ""]
    return "\n".join(parts)


def render_cli_reference(parser: argparse.ArgumentParser | None = None) -> str:
    """The Markdown of every ``pcc`` verb's reference, in the order ``pcc --help`` lists them.

    Parameters
    ----------
    parser : argparse.ArgumentParser, optional
        The top-level parser; default ``pcc_estimation.cli.main.build_parser()``.

    Returns
    -------
    str
        A ``## pcc`` section (the options every verb shares), then one ``## pcc VERB``
        section per sub-command (nested ones as ``## pcc import rosbag``).
    """
    if parser is None:
        from pcc_estimation.cli.main import build_parser

        parser = build_parser()
    verbs = [_verb_section(*verb) for verb in _verbs(parser)]
    return "\n".join([_verb_section((), "", parser), *verbs])


def on_page_markdown(markdown: str, page: Any, **kwargs: Any) -> str:
    """MkDocs event: put the rendered reference at the marker of ``cli.md``."""
    if page.file.src_uri != PAGE:
        return markdown
    if MARKER not in markdown:
        raise ValueError(f"docs/{PAGE}: the marker {MARKER} is missing")
    return markdown.replace(MARKER, render_cli_reference())
