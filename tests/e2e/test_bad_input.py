"""Bad input on the command line: a malformed URL is one line and exit 2 before anything is
created, a lone rotated log part blocks the run like the log itself, and two simulators cannot
share one --link (issue 10, §4)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

PY = sys.executable


def powerbot(*args, cwd, timeout=60):
    return subprocess.run([PY, "-m", "powerbot.app.cli", "--log-level", "error",
                           *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("url", ["tcp://[::1", "tcp://host:port", "tcp://h:99999", "nope://x"])
def test_a_malformed_url_is_one_line_and_exit_2_before_anything_exists(tmp_path, url):
    for args in (["probe", url], ["run", url, "--log", "r.jsonl"]):
        p = powerbot(*args, cwd=tmp_path)
        assert p.returncode == 2, (args, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and url in lines[0] and "Traceback" not in p.stderr, lines
    assert list(tmp_path.iterdir()) == []                # no log, no truth log


def test_sim_checks_its_tcp_address_before_writing_a_truth_log(tmp_path):
    p = powerbot("sim", "--tcp", "x:y", "--truth-log", "t.jsonl", cwd=tmp_path)
    assert p.returncode == 2 and "--tcp" in p.stderr
    assert not (tmp_path / "t.jsonl").exists()


def test_a_lone_rotated_part_blocks_the_run(tmp_path):
    (tmp_path / "r.jsonl.2").write_text("old part\n")
    p = powerbot("run", "--lockstep", "--duration", "1", "--log", "r.jsonl", cwd=tmp_path)
    assert p.returncode == 2 and "--force" in p.stderr, p.stderr
    assert (tmp_path / "r.jsonl.2").read_text() == "old part\n"
    assert not (tmp_path / "r.jsonl").exists()
    p = powerbot("run", "--lockstep", "--duration", "1", "--log", "r.jsonl", "--force",
                 cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert not (tmp_path / "r.jsonl.2").exists()        # --force replaced every part


def _sim(link):
    proc = subprocess.Popen([PY, "-m", "powerbot.app.cli", "--log-level", "error", "sim",
                             "--link", str(link)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    return proc


def _stop(proc):
    proc.send_signal(signal.SIGTERM)
    proc.wait(10)


@pytest.mark.slow
def test_two_simulators_cannot_share_a_link_and_each_removes_only_its_own(tmp_path):
    link = tmp_path / "robot"
    a = _sim(link)
    try:
        ready = json.loads(a.stdout.readline())
        assert os.readlink(link) == ready["pty"]
        b = _sim(link)
        out, err = b.communicate(timeout=20)
        assert b.returncode == 2 and "live pty" in err and str(link) in err, err
        assert os.readlink(link) == ready["pty"]          # A can still be reached
        # somebody else points the link at their own live pty: A must leave it alone
        master, slave = os.openpty()
        try:
            os.unlink(link)
            os.symlink(os.ttyname(slave), link)
            _stop(a)
            assert os.path.islink(link) and os.readlink(link) == os.ttyname(slave)
        finally:
            os.close(master)
            os.close(slave)
    finally:
        if a.poll() is None:
            _stop(a)
    # a dangling link (the pty is gone: a killed simulator's) is simply replaced; point it at
    # a pty number nobody has (a closed pty's number may be reused at once on a busy machine)
    os.unlink(link)
    os.symlink("/dev/pts/987654", link)
    c = _sim(link)
    try:
        ready = json.loads(c.stdout.readline())
        assert os.readlink(link) == ready["pty"]
    finally:
        _stop(c)
    assert not os.path.lexists(link)                       # its own link: removed on exit
