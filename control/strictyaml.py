"""Strict YAML for files a user hands the daemon: the config and reference files (issue 10, §4).

A regular file only (opened non-blocking and checked with ``fstat``, so a FIFO or device is
refused at once instead of hanging), at most :data:`MAX_YAML_BYTES`, UTF-8, no aliases (no
"billion laughs" expansion), nesting at most :data:`MAX_YAML_DEPTH` deep (no
``RecursionError``), and every mapping key once (PyYAML silently keeps the last). Problems are
:class:`StrictYamlError` carrying the file, the key (``<file>`` for the file as a whole), what
was expected and what was found; ``app.config`` and ``control.references`` turn it into their
own errors.

Imports: ``control.errors``, stdlib, PyYAML.
"""

from __future__ import annotations

import os
import pathlib
import stat

import yaml

from powerbot.control.errors import ControlError

__all__ = ["MAX_YAML_BYTES", "MAX_YAML_DEPTH", "StrictYamlError", "load_yaml_file",
           "load_yaml_text", "read_yaml_text"]

#: the longest file read (bytes); the packaged config is about 6 kB
MAX_YAML_BYTES = 256 * 1024
#: the deepest nesting of mappings/lists accepted (the config schema needs 3)
MAX_YAML_DEPTH = 16


class StrictYamlError(ControlError, ValueError):
    """A YAML file refused: ``path``, ``key`` (dotted, or ``<file>``), ``expected``, ``found``."""

    def __init__(self, path: str, key: str, expected: str, found: object) -> None:
        self.path, self.key, self.expected, self.found = path, key, expected, found
        super().__init__(f"{path}: {key}: expected {expected}, found {found!r}")


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISDIR, "a directory"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def read_yaml_text(p: pathlib.Path, src: str) -> str:
    """The text of a regular file of at most :data:`MAX_YAML_BYTES`, as UTF-8.

    Opened non-blocking and checked with ``fstat`` before reading, so a FIFO or a device is
    refused at once instead of hanging.
    """
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise StrictYamlError(src, "<file>", "a readable YAML file",
                              exc.strerror or str(exc)) from exc
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise StrictYamlError(src, "<file>", "a regular file", _kind(st.st_mode))
        if st.st_size > MAX_YAML_BYTES:
            raise StrictYamlError(src, "<file>", f"at most {MAX_YAML_BYTES} bytes",
                              f"{st.st_size} bytes")
        chunks: list[bytes] = []
        total = 0
        while total <= MAX_YAML_BYTES:
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > MAX_YAML_BYTES:
            raise StrictYamlError(src, "<file>", f"at most {MAX_YAML_BYTES} bytes",
                              "a file that keeps growing")
    except OSError as exc:
        raise StrictYamlError(src, "<file>", "a readable YAML file",
                              exc.strerror or str(exc)) from exc
    finally:
        os.close(fd)
    raw = b"".join(chunks)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise StrictYamlError(src, "<file>", "UTF-8 text",
                          f"byte 0x{raw[exc.start]:02x} at offset {exc.start}") from exc


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses aliases (no billion-laughs expansion) and deep nesting (no
    ``RecursionError``); duplicate keys are found on the composed tree (:func:`_duplicates`)."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: yaml.Node | None, index: object) -> yaml.Node | None:
        if self.check_event(yaml.AliasEvent):
            ev = self.peek_event()  # type: ignore[no-untyped-call]  # unannotated in the stub
            raise _YamlRefusal("no aliases (*name)",
                               f"an alias *{ev.anchor} at line {ev.start_mark.line + 1}")
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                mark = self.peek_event().start_mark  # type: ignore[no-untyped-call]  # as above
                raise _YamlRefusal(f"nesting at most {MAX_YAML_DEPTH} levels deep",
                                   f"deeper nesting at line {mark.line + 1}")
            # PyYAML passes a key node, an int or None as index; its stub says int
            return super().compose_node(parent, index)  # type: ignore[arg-type]
        finally:
            self._depth -= 1


class _YamlRefusal(ControlError):
    def __init__(self, expected: str, found: str, key: str = "<file>") -> None:
        super().__init__(found)
        self.expected, self.found, self.key = expected, found, key


def _duplicates(node: yaml.Node, prefix: str) -> None:
    """Refuse a key given twice in any mapping (PyYAML silently keeps the last one)."""
    if isinstance(node, yaml.MappingNode):
        seen: dict[str, int] = {}
        for k, v in node.value:
            name = str(k.value) if isinstance(k, yaml.ScalarNode) else "<complex key>"
            key = f"{prefix}.{name}" if prefix else name
            if name in seen:
                raise _YamlRefusal("each key once", f"it again at line {k.start_mark.line + 1} "
                                   f"(first at line {seen[name]})", key)
            seen[name] = k.start_mark.line + 1
            _duplicates(v, key)
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            _duplicates(v, f"{prefix}[{i}]")


def load_yaml_text(text: str, src: str) -> object:
    """Parse one YAML document strictly (no aliases, bounded nesting, no duplicate keys).

    Raises:
        ConfigError: naming ``src`` and the key (``<file>`` for the file as a whole).
    """
    loader = _StrictLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _duplicates(node, "")
        return loader.construct_document(node)
    except _YamlRefusal as exc:
        raise StrictYamlError(src, exc.key, exc.expected, exc.found) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise StrictYamlError(src, "<file>", "valid YAML",
                          f"{exc.problem or exc.context or 'bad YAML'}{where}") from None
    except yaml.YAMLError as exc:
        raise StrictYamlError(src, "<file>", "valid YAML", str(exc).splitlines()[0]) from None
    except RecursionError:  # belt and braces: the depth check comes first
        raise StrictYamlError(src, "<file>", f"nesting at most {MAX_YAML_DEPTH} levels deep",
                          "deeper nesting") from None
    finally:
        loader.dispose()


def load_yaml_file(p: pathlib.Path, src: str) -> object:
    """:func:`read_config_text` then :func:`load_yaml_text`."""
    return load_yaml_text(read_yaml_text(p, src), src)
