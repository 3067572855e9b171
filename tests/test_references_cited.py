"""Every ``§N.N`` the code and docs cite exists as a heading of the reference it names, in
``docs/reference/`` (issue 9, section 3).

A citation names its file: ``model.md §3.1`` / ``model §3.1`` -> ``model.md``; ``spec §4.2``,
``arcos-protocol.md §4.2``, ``protocol §4.2`` -> ``arcos-protocol.md``. A bare ``§N`` refers to
the reference named last before it on the same line, else to the file's own default: the
protocol reference for ``arcos/``, the simulator's robot side (``sim/`` except the physics) and
the robot files; the model reference for ``control/``, ``app/`` (as when it was part of
``control/``), ``observer/``, ``model/``, ``experiments/``, ``sim/plant.py`` and the docs of
results. A citation of a file that is not in the repository
(or a default that is unknown) fails the test.
"""

from __future__ import annotations

import pathlib
import re
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
REF = ROOT / "docs" / "reference"
FILES = {"model": "model.md", "protocol": "arcos-protocol.md"}
_NAME = {"model.md": "model", "model": "model", "spec": "protocol", "arcos-protocol.md": "protocol",
         "arcos-protocol": "protocol", "protocol": "protocol"}
#: a reference name right before "§" (optionally "'s" / " ")
_CITE = re.compile(r"(?:(?P<name>[A-Za-z][\w./-]*?)(?:'s)?(?:\s+reference)?\s+)?"
                   r"§(?P<sec>\d+(?:\.\d+)*)"
                   r"(?P<more>(?:\s*(?:-|–|,|and|/)\s*§?\d+(?:\.\d+)*)*)")
_MORE = re.compile(r"\d+(?:\.\d+)*")


def _default(rel: str) -> str | None:
    if rel.startswith("docs/reference/"):
        return "protocol" if rel.endswith("arcos-protocol.md") else "model"
    if rel == "docs/conform.md":  # the conformance suite tests the protocol reference
        return "protocol"
    if rel in ("sim/plant.py", "tests/sim/test_plant.py") or rel.startswith((
            "control/", "app/", "observer/", "model/", "experiments/", "tests/control/",
            "tests/app/",
            "tests/observer/", "tests/model/", "tests/experiments/", "docs/",
            "benchmarks/kanayama")):
        return "model"
    if rel.startswith(("arcos/", "sim/", "etc/robots/", "tests/arcos/", "tests/sim/",
                       "tests/e2e/", "tests/peers/", "benchmarks/")):
        return "protocol"
    return None


def _headings(path: pathlib.Path) -> set[str]:
    out = set()
    for line in path.read_text(encoding="utf-8").splitlines():
        m = re.match(r"#+\s+(\d+(?:\.\d+)*)[.\s]", line + " ")
        if m:
            out.add(m.group(1))
    return out


HEADINGS = {k: _headings(REF / f) for k, f in FILES.items()}


def citations(rel: str, text: str) -> list[tuple[int, str | None, str, str]]:
    """``(line, reference key or None, section, the name as written)`` for every citation."""
    out = []
    last: str | None = None
    last_line = 0
    for m in _CITE.finditer(text):  # a name may end the line before its "§"
        n = text.count("\n", 0, m.start("sec")) + 1
        if n != last_line:
            last, last_line = None, n
        name = m.group("name")
        key = _NAME.get(name.lower()) if name else None
        if name and key is None and name.lower().endswith((".md", "peers", "style")):
            key, written = None, name  # a file we do not carry
            out.append((n, None, m.group("sec"), written))
            continue
        if key is None:
            key = last or _default(rel)
        last = key
        secs = [m.group("sec"), *_MORE.findall(m.group("more") or "")]
        for sec in secs:
            out.append((n, key, sec, name or ""))
    return out


def _tracked() -> list[str]:
    p = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if p.returncode != 0:  # not a git checkout: walk the tree
        return [str(f.relative_to(ROOT)) for f in ROOT.rglob("*") if f.is_file()]
    return p.stdout.split()


SOURCES = sorted(f for f in _tracked()
                 if f.endswith((".py", ".md", ".yaml")) and (ROOT / f).is_file()
                 and f != "tests/test_references_cited.py"  # its examples are not citations
                 and "§" in (ROOT / f).read_text(encoding="utf-8"))


def test_references_are_in_the_repository() -> None:
    for f in FILES.values():
        assert (REF / f).is_file()
    assert {"4.2", "7", "1.6"} <= HEADINGS["protocol"]
    assert {"0", "3.1", "7.3"} <= HEADINGS["model"]


@pytest.mark.parametrize("rel", SOURCES)
def test_every_citation_resolves(rel: str) -> None:
    bad = []
    for line, key, sec, written in citations(rel, (ROOT / rel).read_text(encoding="utf-8")):
        if key is None:
            bad.append(f"{rel}:{line}: §{sec} names {written or 'no reference'!r}, not one of "
                       f"docs/reference/{sorted(FILES.values())}")
        elif sec not in HEADINGS[key]:
            bad.append(f"{rel}:{line}: §{sec} is not a heading of docs/reference/{FILES[key]}")
    assert bad == []


def test_checker_can_fail() -> None:
    assert citations("control/x.py", "see model.md §3.1 and §9.9")[1][1:3] == ("model", "9.9")
    assert citations("arcos/x.py", "spec §4.2, model.md §4.2, §1.1")[2][1] == "model"
    assert citations("arcos/x.py", "§1-2")[1][2] == "2"
    assert citations("arcos/x.py", "style.md §2.16")[0][1] is None
    assert citations("docs/x.md", "the protocol reference\n§6.1 and §7")[1][1:3] == ("protocol",
                                                                                      "7")
    assert citations("docs/x.md", "x\n§6.1")[0][1] == "model"
    assert "9.9" not in HEADINGS["model"]
