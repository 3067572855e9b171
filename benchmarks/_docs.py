"""Write a benchmark's generated table into a document, between two marker comments."""

from __future__ import annotations

import pathlib


def write_between_markers(path: str | pathlib.Path, text: str, begin: str, end: str) -> None:
    """Replace what stands between ``begin`` and ``end`` in ``path`` with ``text``.

    The hand-written prose around the markers is kept. A file without both markers (or no
    file at all) is written anew, holding just the marked block.
    """
    path = pathlib.Path(path)
    old = path.read_text() if path.exists() else ""
    if begin in old and end in old.split(begin, 1)[1]:
        head, rest = old.split(begin, 1)
        _, tail = rest.split(end, 1)
        path.write_text(f"{head}{begin}\n{text}\n{end}{tail}")
    else:
        path.write_text(f"{begin}\n{text}\n{end}\n")
