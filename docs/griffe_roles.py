"""A Griffe extension for the docs build: the Sphinx roles of the numpydoc docstrings
(``:class:`~flatmpc.Scenario```, ``:func:`plan```, ``:data:`MODES```, ...) as Markdown code
spans, which is how mkdocstrings shows a name it does not link (``~`` keeps the last
component, as Sphinx shows it)."""

from __future__ import annotations

import re
from typing import Any

from griffe import Extension

_ROLE = re.compile(r":(?:py:)?(?:mod|class|func|meth|attr|data|obj|exc|const|ref):`(~?)([^`]+)`")


def _code(m: re.Match[str]) -> str:
    name = m.group(2).strip()
    if m.group(1):
        name = name.rsplit(".", 1)[-1]
    return f"`{name}`"


class SphinxRoles(Extension):
    """Rewrites the roles of every docstring Griffe loads."""

    def on_instance(self, *, obj: Any, **kwargs: Any) -> None:
        doc = getattr(obj, "docstring", None)
        if doc is not None and ":`" in doc.value:
            doc.value = _ROLE.sub(_code, doc.value)
