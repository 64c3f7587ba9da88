"""Griffe extension: Sphinx roles in the docstrings (``:func:`name```) shown as code.

The package's docstrings are numpydoc and name other objects with Sphinx roles; mkdocstrings
would print the role literally. They become inline code: ``~a.b.c`` shows ``c``, ``.x`` shows
``x``, as Sphinx shows them.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(?:mod|func|class|data|attr|meth|exc|obj|const):`([^`]+)`")


def _shown(match: re.Match[str]) -> str:
    target = match.group(1).strip()
    if target.startswith("~"):
        target = target[1:].rsplit(".", 1)[-1]
    return f"`{target.lstrip('.')}`"


def strip_roles(text: str) -> str:
    """``text`` with every Sphinx cross-reference role replaced by inline code."""
    return _ROLE.sub(_shown, text)


class SphinxRolesAsCode(griffe.Extension):
    """Rewrites every loaded object's docstring with :func:`strip_roles`."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = strip_roles(obj.docstring.value)
