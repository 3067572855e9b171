"""Bad config input gets one clear, short error naming the file and the key — never a hang,
a flood or a traceback (issue 10, §4)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from powerbot.app.config import (
    MAX_CONFIG_BYTES,
    MAX_MESSAGE_CHARS,
    ConfigError,
    load_config,
)

#: the 262-byte "billion laughs" that made a 58 MB error line
LAUGHS = "\n".join(
    ["a: &a [x, x, x, x, x, x, x, x, x]"]
    + [f"{chr(98 + i)}: &{chr(98 + i)} [*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, "
       f"*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}]" for i in range(8)]
    + ["run: {trajectory: *i}"]) + "\n"


def _error(tmp_path, content: bytes | str, name="c.yaml") -> ConfigError:
    p = tmp_path / name
    p.write_bytes(content if isinstance(content, bytes) else content.encode())
    t0 = time.monotonic()
    with pytest.raises(ConfigError) as info:
        load_config(p)
    assert time.monotonic() - t0 < 5.0
    msg = str(info.value)
    assert str(p) in msg and len(msg) <= MAX_MESSAGE_CHARS + 5, (len(msg), msg[:400])
    return info.value


def test_aliases_are_refused_before_any_expansion(tmp_path):
    err = _error(tmp_path, LAUGHS)
    assert err.key == "<file>" and "alias" in str(err) and "line 2" in str(err)
    # a single, harmless alias too: the rule is simple
    assert "alias" in str(_error(tmp_path, "run: &r {trajectory: x}\nlimits: *r\n"))


def test_input_size_is_capped(tmp_path):
    big = "# " + "x" * (MAX_CONFIG_BYTES + 10) + "\n"
    assert "bytes" in str(_error(tmp_path, big))


def test_deep_nesting_is_an_error_not_a_recursion_error(tmp_path):
    err = _error(tmp_path, "run: " + "[" * 20000 + "]" * 20000 + "\n")
    assert "nesting" in str(err)
    err = _error(tmp_path, "a:\n" + "".join("  " * i + f"k{i}:\n" for i in range(1, 40)))
    assert "nesting" in str(err)


def test_only_regular_files_are_read(tmp_path):
    fifo = tmp_path / "c.fifo"
    os.mkfifo(fifo)
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match=r"regular file.*FIFO"):
        load_config(fifo)
    assert time.monotonic() - t0 < 1.0                  # no hang waiting for a writer
    with pytest.raises(ConfigError, match="directory"):
        load_config(tmp_path)


def test_duplicate_keys_are_refused_naming_the_key(tmp_path):
    err = _error(tmp_path, "run:\n  period_s: 0.1\nlink: {}\nrun:\n  period_s: 0.2\n")
    assert err.key == "run" and "line 4" in str(err) and "first at line 1" in str(err)
    err = _error(tmp_path, "run:\n  period_s: 0.1\n  period_s: 0.2\n")
    assert err.key == "run.period_s"


def test_binary_garbage_names_the_file(tmp_path):
    err = _error(tmp_path, bytes(range(256)) * 4)
    assert err.key == "<file>" and "UTF-8" in str(err)


def test_long_values_are_cut_but_the_key_is_kept(tmp_path):
    err = _error(tmp_path, "run:\n  trajectory: [" + ", ".join(["x" * 50] * 2000) + "]\n")
    assert "run.trajectory" in str(err) and str(err).endswith("…")
    err = _error(tmp_path, "run:\n  " + "k" * 900 + ": 1\n")
    assert "run." + "k" * 90 in str(err)         # even a monster key keeps its start
    err = _error(tmp_path, "run: [\n")
    assert "valid YAML" in str(err) and "line" in str(err)


@pytest.mark.slow
def test_cli_refuses_a_fifo_config_at_once(tmp_path):
    fifo = tmp_path / "c.fifo"
    os.mkfifo(fifo)
    p = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "--log-level", "error",
                        "run", "--lockstep", "--config", str(fifo), "--log", "x.jsonl"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and str(fifo) in p.stderr and "FIFO" in p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "x.jsonl").exists()
    assert len(p.stderr.strip().splitlines()) == 1


def test_reference_files_are_read_as_strictly(tmp_path):
    from powerbot.control.references import ReferenceConfigError, load_reference

    p = tmp_path / "ref.yaml"
    p.write_text(LAUGHS)
    with pytest.raises(ReferenceConfigError, match="alias"):
        load_reference(p)
    p.write_text("kind: line\nkind: circle\n")
    with pytest.raises(ReferenceConfigError, match="kind"):
        load_reference(p)
