"""A griffe extension for the API pages: the docstrings' reStructuredText roles
(``:func:`name```, ``:class:`~pkg.Name```, ``:mod:`.module```) shown as inline code, and an
entry that documents several names at once (``kin, views: ...``) given to each name."""

from __future__ import annotations

import re
from typing import Any

from griffe import Extension, Object

ROLE = re.compile(r":(?:py:)?(?:func|class|mod|meth|attr|data|exc|obj|const):`(~?)\.?([^`]+)`")


def _code(m: re.Match[str]) -> str:
    name = m.group(2)
    return f"`{name.rsplit('.', 1)[-1] if m.group(1) else name}`"


SHARED = re.compile(r"^(\s+)(\w+(?:, \w+)+)(:\s.*|:)$")


def _split_shared(text: str) -> str:
    """``    a, b: text`` (and its indented continuation lines) -> one entry per name."""
    lines, out, i = text.split("\n"), [], 0
    while i < len(lines):
        m = SHARED.match(lines[i])
        if m is None:
            out.append(lines[i])
            i += 1
            continue
        indent, names, rest = m.groups()
        j = i + 1
        while j < len(lines) and lines[j].strip() and \
                len(lines[j]) - len(lines[j].lstrip()) > len(indent):
            j += 1
        for name in names.split(", "):
            out += [f"{indent}{name}{rest}", *lines[i + 1:j]]
        i = j
    return "\n".join(out)


class SphinxRoles(Extension):
    """Rewrite every docstring before it is parsed."""

    def on_instance(self, *, obj: Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = _split_shared(ROLE.sub(_code, obj.docstring.value))
