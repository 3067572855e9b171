"""``powerbot conform`` against our simulator: in lockstep (every check, every quirk, on a
virtual clock) and as a user runs it (a real ``powerbot sim`` on a pty, the CLI in a
subprocess, exit codes, --json and --report)."""

from __future__ import annotations

import dataclasses
import json
import os
import pty
import subprocess
import sys

import pytest

from powerbot.app.fieldlog import read_log, validate_log
from powerbot.arcos import commands as cmds
from powerbot.arcos.conform import CHECKS, CheckResult, Level, Result
from powerbot.arcos.conform import checks as _checks  # noqa: F401 (registers the checks)
from powerbot.arcos.conform.bench import Bench
from powerbot.arcos.conform.core import Check, Outcome
from powerbot.sim.firmware import QUIRKS, FirmwareConfig, SessionState
from powerbot.sim.lockstep import LockstepRobot, VirtualClock

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

#: what each deliberate deviation must break, and nothing else
QUIRK_BREAKS = {
    "moves-without-enable": {"session.motors-gated"},
    "watchdog-warns-only": {"safety.watchdog-stops"},
    "accepts-bad-checksum": {"robust.bad-checksum-close", "robust.bad-checksum-vel"},
    "ignores-bare-open": {"handshake.open-bare"},
    "ignores-setv": {"cmd.setv"},
    "ignores-estop": {"safety.estop"},
    "wrong-dist-conv": {"sip.odometry-scale", "sip.position-wrap", "cmd.move"},
}
#: skips the plain simulator may show (no serial line in lockstep; optional IO packets)
ALLOWED_SKIPS = {"handshake.hostbaud", "opt.io"}


def _lockstep(quirks: frozenset[str] = frozenset(), *, motion: bool = True
              ) -> tuple[Bench, LockstepRobot]:
    clock = VirtualClock()
    robot = LockstepRobot(clock, config=FirmwareConfig(quirks=quirks))
    bench = Bench(robot.transport, clock=clock, url="lockstep", allow_motion=motion,
                  allow_long_drive=motion)
    bench.discover()
    return bench, robot


def _bad(results: list[CheckResult]) -> set[str]:
    return {r.id for r in results if r.result in (Result.FAIL, Result.ERROR)}


def test_plain_simulator_passes_every_check_with_motion():
    bench, robot = _lockstep()
    after: list[tuple[str, bool, bool, str]] = []

    def on_result(r: CheckResult) -> None:   # the robot is left safe after every check
        fw = robot.firmware
        truth = robot.truth()
        still = abs(truth["v_m_s"]) < 0.005 and abs(truth["w_rad_s"]) < 0.01
        after.append((r.id, fw.motors_enabled, still, fw.state.value))

    results = bench.run(CHECKS, on_result=on_result)
    assert _bad(results) == set(), [(r.id, r.detail) for r in results if r.id in _bad(results)]
    skipped = {r.id for r in results if r.result is Result.SKIP}
    assert skipped <= ALLOWED_SKIPS, skipped
    musts = [r for r in results if r.level is Level.MUST]
    assert musts and all(r.result is Result.PASS for r in musts)
    for cid, motors, still, state in after:   # stopped (within the client's 5 mm/s rest
        assert not motors and still and state == SessionState.WAIT_SYNC.value, cid  # rule)


@pytest.mark.parametrize("quirk", sorted(QUIRKS))
def test_each_quirk_breaks_exactly_its_checks(quirk):
    bench, _ = _lockstep(frozenset([quirk]))
    results = bench.run(CHECKS)
    assert _bad(results) == QUIRK_BREAKS[quirk], \
        [(r.id, r.detail) for r in results if r.id in _bad(results) ^ QUIRK_BREAKS[quirk]]


def test_every_quirk_has_its_expectation():
    assert set(QUIRK_BREAKS) == set(QUIRKS)
    ids = {c.id for c in CHECKS}
    assert all(v <= ids for v in QUIRK_BREAKS.values())


def test_without_allow_motion_the_robot_never_moves():
    bench, robot = _lockstep(frozenset(["moves-without-enable"]), motion=False)
    poses = []
    results = bench.run(CHECKS, on_result=lambda r: poses.append(robot.plant.true_pose()))
    motion = {c.id for c in CHECKS if c.motion}
    for r in results:
        if r.id in motion:
            assert r.result is Result.SKIP and "--allow-motion" in r.detail
    assert all(p == (0.0, 0.0, 0.0) for p in poses)
    # the quirk breaks only a motion check, so nothing fails without motion
    assert _bad(results) == set()


def test_a_broken_check_is_an_error_and_the_run_goes_on():
    bench, robot = _lockstep(motion=False)

    def boom(b: Bench) -> Outcome:
        with b.session(enable=True):
            raise ValueError("bug in a check")

    def fine(b: Bench) -> Outcome:
        return Outcome.passed("ok")

    res = bench.run([Check("x.boom", "t", "§8", Level.MUST, boom),
                     Check("x.fine", "t", "§8", Level.MAY, fine)])
    assert [r.result for r in res] == [Result.ERROR, Result.PASS]
    assert "ValueError: bug in a check" in res[0].detail
    assert not robot.firmware.motors_enabled
    assert robot.firmware.state is SessionState.WAIT_SYNC


# ------------------------------------------------------------------ the CLI, as users run it

def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "powerbot.app.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, check=False)


@pytest.fixture
def sim_pty(request, tmp_path):
    args = getattr(request, "param", ())
    link = str(tmp_path / "robot")
    proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "sim", "--link",
                             link, *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    line = proc.stdout.readline()
    assert json.loads(line)["event"] == "ready"
    yield link
    proc.terminate()
    proc.wait(10)


@pytest.mark.slow
def test_cli_json_and_report_against_powerbot_sim(sim_pty, tmp_path):
    rep = tmp_path / "rep"
    p = _cli("conform", sim_pty, "--json", "--report", str(rep),
             "--only", "handshake.sync-echo,handshake.config,handshake.hostbaud,sip.layout")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["server"]["subclass"] == "powerbot" and doc["url"] == sim_pty
    assert [c["id"] for c in doc["checks"]] == ["handshake.sync-echo", "handshake.config",
                                                "handshake.hostbaud", "sip.layout"]
    assert all(c["result"] == "pass" for c in doc["checks"]), doc["checks"]
    assert set(doc["checks"][0]) >= {"id", "title", "level", "section", "result", "detail",
                                     "figures"}
    assert doc["checks"][2]["figures"]["baud"] == 38400
    assert doc["summary"]["musts_pass"] is True
    log = read_log(rep / "packets.jsonl")
    assert validate_log(log, require_summary=False) == []
    assert log.of("rx") and log.of("tx") and len(log.of("check")) == 8
    assert "handshake.config" in (rep / "report.md").read_text()


@pytest.mark.slow
@pytest.mark.parametrize("sim_pty", [("--firmware-quirks", "ignores-setv")], indirect=True)
def test_cli_fails_a_quirky_simulator_with_exit_1(sim_pty):
    # no latency-judged check here: real-time results must not depend on the machine's load
    p = _cli("conform", sim_pty, "--allow-motion", "--only",
             "cmd.setv,session.motors-off-after-open")
    assert p.returncode == 1, p.stdout + p.stderr
    rows = {ln.split()[2]: ln.split()[0] for ln in p.stdout.splitlines()
            if ln.startswith(("PASS", "FAIL"))}
    assert rows == {"cmd.setv": "FAIL", "session.motors-off-after-open": "PASS"}
    assert "WARNING: moving the robot" in p.stderr and p.stderr.count("WARNING: moving") == 1
    assert "verdict: does not conform" in p.stdout


@pytest.mark.slow  # a `powerbot` subprocess
def test_cli_nothing_answers_on_a_silent_pty_exits_3():
    master, slave = pty.openpty()
    try:
        p = _cli("conform", os.ttyname(slave), "--timeout", "1")
    finally:
        os.close(master)
        os.close(slave)
    assert p.returncode == 3, p.stderr
    assert "no ARCOS robot answered" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.parametrize("args,needle", [
    (("--only", "no.such-check", "/dev/null"), "unknown check id"),
    ((), "no URL given"),
    (("ftp://host",), "unknown URL scheme"),
])
@pytest.mark.slow  # a `powerbot` subprocess
def test_cli_usage_errors_exit_2(args, needle):
    p = _cli("conform", *args)
    assert p.returncode == 2 and needle in p.stderr and "Traceback" not in p.stderr


@pytest.mark.slow  # a `powerbot` subprocess
def test_cli_list_names_every_check():
    p = _cli("conform", "--list")
    assert p.returncode == 0
    assert [ln.split()[0] for ln in p.stdout.splitlines()] == [c.id for c in CHECKS]


@pytest.mark.slow  # a `powerbot` subprocess
def test_sim_rejects_an_unknown_quirk():
    p = _cli("sim", "--firmware-quirks", "moves-without-enable,flies")
    assert p.returncode == 2 and "unknown quirk 'flies'" in p.stderr


def test_ctrl_c_in_the_middle_of_a_motion_leaves_the_robot_stopped_and_disabled():
    bench, robot = _lockstep()

    def interrupted(b: Bench) -> Outcome:
        with b.session(enable=True) as s:
            s.send(cmds.vel(0.3), "VEL")
            s.collect(2.0)
            assert robot.truth()["v_m_s"] > 0.25
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        bench.run([Check("x.move", "t", "§8", Level.MUST, interrupted, motion="drives")])
    truth = robot.truth()
    assert abs(truth["v_m_s"]) < 0.005 and not robot.firmware.motors_enabled
    assert robot.firmware.state is SessionState.WAIT_SYNC


def test_motions_are_sized_from_the_robot_limits():
    bench, _ = _lockstep()
    m = bench.motion_limits()
    assert m is not None and m.v_m_s == pytest.approx(0.1) and m.move_m == pytest.approx(0.1)
    assert bench.limits is not None
    bench.limits = dataclasses.replace(bench.limits, v_max_m_s=0.12)
    m = bench.motion_limits()
    assert m is not None and m.v_m_s == pytest.approx(0.06)
    bench.limits = None            # no limits known (arcos.limits.Limits are always > 0)
    assert bench.motion_limits() is None
    (r,) = bench.run([c for c in CHECKS if c.id == "cmd.vel"])
    assert r.result is Result.SKIP and "limits are unknown or 0" in r.detail
