"""MkDocs hook: links from the site's pages to repository files outside docs/ become plain text.

The rig builder's guide (hw/README.md, included into rig-builder.md) and the changelog link to files
beside them in the repository (the DBC, hw/c/README.md). On GitHub those links work; the site holds
only docs/, so there each such link is shown as its text (a code span naming the file), and
``mkdocs build --strict`` does not fail on it. Links inside docs/ and to web addresses are left alone.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

LINK = re.compile(r"(?<!!)\[([^\]]+)\]\(([^)\s]+)\)")


def on_page_markdown(markdown, page, config, files):
    src = Path(page.file.src_uri)

    def outside(target: str) -> bool:
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith(("#", "/")):
            return False
        path = posixpath.normpath(posixpath.join(posixpath.dirname(src.as_posix()), target.split("#")[0]))
        return path.startswith("..")  # outside docs/: a missing page inside docs/ stays a broken link

    def repl(m: re.Match) -> str:
        text, target = m.group(1), m.group(2)
        return text if outside(target) else m.group(0)

    return LINK.sub(repl, markdown)
