"""``powerbot conform`` against our simulator: in lockstep (every check, every quirk, on a
virtual clock) and as a user runs it (a real ``powerbot sim`` on a pty, the CLI in a
subprocess, exit codes, --json and --report)."""

from __future__ import annotations

import dataclasses
import json
import os
import pty
import socket
import subprocess
import sys
import threading

import pytest

from powerbot.app.fieldlog import read_log, validate_log
from powerbot.arcos import commands as cmds
from powerbot.arcos.codec import Decoder, encode_packet
from powerbot.arcos.conform import CHECKS, CheckResult, Level, Result
from powerbot.arcos.conform import checks as _checks  # noqa: F401 (registers the checks)
from powerbot.arcos.conform.bench import REOPEN_S, Bench
from powerbot.arcos.conform.core import (
    PHASE_CLOSE,
    PHASE_MALFORMED,
    PHASE_RESYNC,
    PHASES,
    Check,
    ConformError,
    Outcome,
    check,
)
from powerbot.arcos.errors import LinkLost, TransportError
from powerbot.sim.firmware import QUIRKS, FirmwareConfig, SessionState
from powerbot.sim.lockstep import LockstepRobot, LockstepTransport, VirtualClock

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


def _is_close(data: bytes) -> bool:
    return any(p.type == 2 and p.payload for p in Decoder().feed(data, 0.0))


class _OneClientServer:
    """The transport side of MobileSim/AMRISim on TCP (spec §9.1, §9.3), over the lockstep
    robot: the port takes one client (a second open is refused) and the server hangs up on
    the first CLOSE after a handshake (it closes the socket; the session ends; with
    ``hangup_on_close="silent"`` it goes silent and leaves the socket open, as AMRISim built on
    AriaCoda, whose ``ArSocket::close()`` keeps the descriptor). With
    ``wedge``, an ``FA FB FF`` header wedges its packet parser for good (as AMRISim's), and
    with ``reaccept`` the port takes new clients (``"silent"``: takes the connection but
    never answers on it, as AMRISim's abandoned port)."""

    def __init__(self, robot: LockstepRobot, *, wedge: bool = False,
                 reaccept: bool | str = False, hangup_on_close: bool | str = True) -> None:
        self.robot = robot
        self.opens = 0
        self.wedge, self.reaccept, self.hangup_on_close = wedge, reaccept, hangup_on_close

    def open_link(self) -> _OneClientServer._Link:
        self.opens += 1
        if self.opens > 1 and not self.reaccept:
            raise TransportError("cannot open tcp://sim: connection refused")
        if self.opens > 1 and self.reaccept == "silent":
            return self._Silent(self.robot.clock)
        return self._Link(self.robot.transport(), self)

    class _Silent:
        def __init__(self, clock: VirtualClock) -> None:
            self.clock, self.url, self.is_serial, self.baud = clock, "tcp://sim", False, 9600

        def write(self, data: bytes) -> None:
            pass

        def read(self, timeout_s: float) -> bytes:
            self.clock.sleep(timeout_s)
            return b""

        def set_baud(self, baud: int) -> None:
            pass

        def close(self) -> None:
            pass

    class _Link:
        def __init__(self, inner: LockstepTransport, server: _OneClientServer) -> None:
            self.inner, self.url, self.is_serial, self.baud = inner, "tcp://sim", False, 9600
            self.server = server
            self.hung_up = self.wedged = self.silent = False

        def write(self, data: bytes) -> None:
            if self.hung_up:
                raise LinkLost("tcp://sim: write failed, peer gone")
            if self.server.wedge and b"\xfa\xfb\xff" in data:
                self.wedged = True
            if self.wedged or self.silent:
                return                 # swallowed by the wedged parser / the dead session
            self.inner.write(data)
            if _is_close(data) and self.server.hangup_on_close == "silent":
                self.silent = True
            elif _is_close(data) and self.server.hangup_on_close:
                self.hung_up = True
                self.inner.close()

        def read(self, timeout_s: float) -> bytes:
            if self.hung_up:
                raise LinkLost("tcp://sim: hangup (readable but no data)")
            if self.silent:
                self.inner.read(timeout_s)   # time passes; nothing more is ever delivered
                return b""
            return self.inner.read(timeout_s)

        def set_baud(self, baud: int) -> None:
            pass

        def close(self) -> None:
            self.inner.close()


def _bad(results: list[CheckResult]) -> set[str]:
    return {r.id for r in results if r.result in (Result.FAIL, Result.ERROR)}


def test_plain_simulator_passes_every_check_with_motion():
    clock = VirtualClock()
    robot = LockstepRobot(clock)
    opened: list[LockstepTransport] = []

    def open_link() -> LockstepTransport:
        opened.append(robot.transport())
        return opened[-1]

    bench = Bench(open_link, clock=clock, url="lockstep", allow_motion=True,
                  allow_long_drive=True)
    bench.discover()
    after: list[tuple[str, bool, bool]] = []

    def on_result(r: CheckResult) -> None:   # the robot is left safe after every check
        truth = robot.truth()
        still = abs(truth["v_m_s"]) < 0.005 and abs(truth["w_rad_s"]) < 0.01
        after.append((r.id, robot.firmware.motors_enabled, still))

    results = bench.run(CHECKS, on_result=on_result)
    assert _bad(results) == set(), [(r.id, r.detail) for r in results if r.id in _bad(results)]
    skipped = {r.id for r in results if r.result is Result.SKIP}
    assert skipped <= ALLOWED_SKIPS, skipped
    musts = [r for r in results if r.level is Level.MUST]
    assert musts and all(r.result is Result.PASS for r in musts)
    for cid, motors, still in after:   # stopped (within the client's 5 mm/s rest rule)
        assert not motors and still, cid
    # the run's session ends with CLOSE; one link held for the whole run
    assert robot.firmware.state is SessionState.WAIT_SYNC
    assert len(opened) == 1 and not opened[0].closed and bench.links_opened == 1
    bench.close()
    assert opened[0].closed


def test_a_check_with_an_unknown_phase_is_refused_with_the_phases_expected():
    with pytest.raises(ConformError) as err:
        check("x.bad-phase", "t", "1", Level.MUST, phase=PHASE_RESYNC + 1)(lambda b: None)
    assert err.value.expected == PHASES and err.value.found == PHASE_RESYNC + 1
    assert "x.bad-phase" in str(err.value) and all(c.id != "x.bad-phase" for c in CHECKS)


def test_phases_run_the_session_checks_first_and_the_resync_checks_last():
    bench, _ = _lockstep(motion=False)
    results = bench.run(CHECKS)
    phase = {c.id: c.phase for c in CHECKS}
    seen = [phase[r.id] for r in results]
    assert seen == sorted(seen) and set(seen) == set(PHASES)
    assert [r.id for r in results if phase[r.id] == PHASE_CLOSE] == ["session.close-stops-sips"]
    assert {r.id for r in results if phase[r.id] == PHASE_MALFORMED} == \
        {c.id for c in CHECKS if c.id.startswith("robust.")}


def test_a_server_that_hangs_up_on_close_is_judged_on_one_session():
    """MobileSim/AMRISim serve one TCP client and hang up on CLOSE (§9.3): everything one
    session can show is judged; what needs a second handshake is skipped with the reason."""
    clock = VirtualClock()
    robot = LockstepRobot(clock)
    server = _OneClientServer(robot)
    bench = Bench(server.open_link, clock=clock, url="tcp://sim", allow_motion=True,
                  allow_long_drive=True)
    bench.discover()
    results = {r.id: r for r in bench.run(CHECKS)}
    resync = {c.id for c in CHECKS if c.phase == PHASE_RESYNC}
    assert {i for i, r in results.items() if r.result is Result.SKIP} - ALLOWED_SKIPS == resync
    for i in resync:
        assert "hung up on CLOSE" in results[i].detail and "refused" in results[i].detail, i
    assert _bad(list(results.values())) == set()
    close = results["session.close-stops-sips"]
    assert close.result is Result.PASS and close.figures["hung_up"] is True
    # the URL was tried again for REOPEN_S once, not once per skipped check
    assert 2 <= server.opens <= 2 + REOPEN_S / 0.25
    assert bench.links_opened == 1 and bench.hangups_after_close == 1
    truth = robot.truth()
    assert abs(truth["v_m_s"]) < 0.005 and not robot.firmware.motors_enabled


@pytest.mark.parametrize("reaccept", [True, False, "silent"],
                         ids=["reaccepts", "one-client", "silent-port"])
def test_a_server_wedged_by_a_check_is_reconnected_or_the_rest_errs(reaccept):
    """A malformed-input check that wedges the server's parser (AMRISim and the over-long
    length byte) fails alone: the health probe after it drops the link and the rest runs on
    a new one; a server that accepts no new link makes the rest errors that say why."""
    clock = VirtualClock()
    robot = LockstepRobot(clock)
    server = _OneClientServer(robot, wedge=True, reaccept=reaccept, hangup_on_close=False)
    bench = Bench(server.open_link, clock=clock, url="tcp://sim", allow_motion=True)
    bench.discover()
    results = bench.run(CHECKS)
    assert bench.wedged_by == ["robust.overlong"]
    later = {c.id for c in CHECKS if c.phase > PHASE_MALFORMED}
    if reaccept is True:
        assert _bad(results) == {"robust.overlong"} and bench.links_opened == 2
    else:
        assert _bad(results) == {"robust.overlong"} | later
        for r in results:
            if r.id in later:
                assert "stopped answering" in r.detail and "robust.overlong" in r.detail, r
                assert ("answers no handshake" if reaccept else "refused") in r.detail, r
    truth = robot.truth()
    assert abs(truth["v_m_s"]) < 0.005 and not robot.firmware.motors_enabled


def test_mobilesim_like_simulator_fails_exactly_its_two_deviations():
    """MobileSim's two quirks (§9.3) behind a one-client, hang-up-on-CLOSE port: the
    motors-gated and watchdog-stops fail, the second-session checks skip, nothing else."""
    clock = VirtualClock()
    robot = LockstepRobot(clock, config=FirmwareConfig(
        quirks=frozenset({"moves-without-enable", "watchdog-warns-only"})))
    bench = Bench(_OneClientServer(robot).open_link, clock=clock, url="tcp://sim",
                  allow_motion=True)
    bench.discover()
    results = bench.run(CHECKS)
    assert _bad(results) == {"session.motors-gated", "safety.watchdog-stops"}


def test_amrisim_like_server_gives_the_amrisim_table():
    """What AMRISim 26e07b9 showed (README, docs/conform.md), rebuilt from its behaviours: the
    watchdog only warns, SETV does not cap VEL, an FA FB FF header wedges the parser, CLOSE
    silences the session without closing the socket, and the port never serves a second
    client. Exactly those three checks fail, and the ones after the wedge cannot run."""
    clock = VirtualClock()
    robot = LockstepRobot(clock, config=FirmwareConfig(
        quirks=frozenset({"watchdog-warns-only", "ignores-setv"})))
    server = _OneClientServer(robot, wedge=True, reaccept="silent", hangup_on_close="silent")
    bench = Bench(server.open_link, clock=clock, url="tcp://sim", allow_motion=True)
    bench.discover()
    results = {r.id: r for r in bench.run(CHECKS)}
    fails = {i for i, r in results.items() if r.result is Result.FAIL}
    errors = {i for i, r in results.items() if r.result is Result.ERROR}
    assert fails == {"safety.watchdog-stops", "cmd.setv", "robust.overlong"}
    assert errors == {c.id for c in CHECKS if c.phase > PHASE_MALFORMED}
    # and without the wedge: CLOSE is judged, the second sessions are skipped
    clock = VirtualClock()
    robot = LockstepRobot(clock)
    server = _OneClientServer(robot, reaccept="silent", hangup_on_close="silent")
    bench = Bench(server.open_link, clock=clock, url="tcp://sim")
    bench.discover()
    results = {r.id: r for r in bench.run([c for c in CHECKS if c.phase > PHASE_MALFORMED])}
    assert results.pop("session.close-stops-sips").result is Result.FAIL
    for r in results.values():
        assert r.result is Result.SKIP and "silent on CLOSE" in r.detail, r


class _SpoiledEcho:
    """A lockstep link whose SYNC1 echo carries one extra byte (type 1 still, so ARIA's
    handshake goes on): only the verbatim-echo check can see it."""

    def __init__(self, inner: LockstepTransport) -> None:
        self.inner, self.url, self.is_serial, self.baud = inner, "lockstep", False, 9600

    def write(self, data: bytes) -> None:
        self.inner.write(data)

    def read(self, timeout_s: float) -> bytes:
        return self.inner.read(timeout_s).replace(cmds.sync1(), encode_packet(b"\x01\x07"))

    def set_baud(self, baud: int) -> None:
        pass

    def close(self) -> None:
        self.inner.close()


def test_the_first_handshake_is_judged_byte_for_byte():
    clock = VirtualClock()
    robot = LockstepRobot(clock)
    bench = Bench(lambda: _SpoiledEcho(robot.transport()), clock=clock, url="lockstep")
    bench.discover()
    ids = ("handshake.sync-echo", "handshake.identity", "handshake.open-int")
    res = {r.id: r for r in bench.run([c for c in CHECKS if c.id in ids])}
    assert res["handshake.sync-echo"].result is Result.FAIL
    assert "SYNC1 answered with fa fb 04 01 07" in res["handshake.sync-echo"].detail
    assert res["handshake.identity"].result is Result.PASS
    assert res["handshake.open-int"].result is Result.PASS


class _SerialLine:
    """The lockstep link as a serial line: bytes cross only while both ends run at the same
    speed (the robot's follows its HOSTBAUD requests, and CLOSE takes it back to 9600)."""

    def __init__(self, robot: LockstepRobot) -> None:
        self.inner, self.robot = robot.transport(), robot
        self.url, self.is_serial, self.baud, self.robot_baud = "lockstep-serial", True, 9600, 9600
        self.bauds: list[int] = []

    def _follow(self) -> None:
        b = self.robot.firmware.take_baud_request()
        if b is not None:
            self.robot_baud = b

    def write(self, data: bytes) -> None:
        self._follow()
        if self.baud == self.robot_baud:
            self.inner.write(data)

    def read(self, timeout_s: float) -> bytes:
        data = self.inner.read(timeout_s)
        self._follow()
        return data if self.baud == self.robot_baud else b""

    def set_baud(self, baud: int) -> None:
        self.baud = baud
        self.bauds.append(baud)

    def close(self) -> None:
        self.inner.close()


def test_on_a_serial_line_each_session_starts_at_the_starting_baud():
    """HOSTBAUD switches the first session to 38400; after its CLOSE the robot is back at
    9600, so the bench puts the held line back there too (ARIA's disconnect, §4.3)."""
    clock = VirtualClock()
    robot = LockstepRobot(clock)
    line = _SerialLine(robot)
    bench = Bench(lambda: line, clock=clock, url="lockstep-serial")
    bench.discover()
    ids = ("handshake.hostbaud", "session.second-after-close", "handshake.sync-retry")
    res = {r.id: r for r in bench.run([c for c in CHECKS if c.id in ids])}
    assert all(r.result is Result.PASS for r in res.values()), res
    assert res["handshake.hostbaud"].figures["baud"] == 38400
    assert line.bauds[:2] == [38400, 9600] and line.bauds[-1] == 9600 and line.baud == 9600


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


# ------------------------------------------------------------------ one link, real sockets

class _OneClientPort:
    """A TCP port that takes exactly one client and then closes its listener (as AMRISim and
    MobileSim do, §9.1), piping bytes to a ``powerbot sim --tcp``; with ``hangup_on_close``
    it also hangs up on the client's first CLOSE(1) (§9.3)."""

    def __init__(self, target: str, *, hangup_on_close: bool) -> None:
        host, port = target.rsplit(":", 1)
        self.target = (host, int(port))
        self.hangup_on_close = hangup_on_close
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.accepted = 0
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        import select

        client, _ = self.listener.accept()
        self.accepted += 1
        self.listener.close()            # a second client is refused
        upstream = socket.create_connection(self.target)
        decoder = Decoder()
        try:
            while True:
                ready, _, _ = select.select([client, upstream], [], [], 30.0)
                if not ready:
                    return
                for src in ready:
                    data = src.recv(65536)
                    if not data:
                        return
                    (upstream if src is client else client).sendall(data)
                    if src is client and self.hangup_on_close and any(
                            p.type == 2 and p.payload for p in decoder.feed(data, 0.0)):
                        return
        finally:
            client.close()
            upstream.close()


@pytest.fixture
def sim_tcp():
    proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "sim", "--tcp",
                             "127.0.0.1:0"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    ready = json.loads(proc.stdout.readline())
    assert ready["event"] == "ready"
    yield ready["tcp"]
    proc.terminate()
    proc.wait(10)


ONE_LINK_CHECKS = ("handshake.sync-echo,handshake.config,robust.garbage,"
                   "session.close-stops-sips,session.second-after-close,"
                   "session.second-after-vanish")


@pytest.mark.slow
@pytest.mark.parametrize("hangup", [False, True], ids=["one-client", "hangs-up-on-close"])
def test_cli_holds_one_link_for_the_whole_run(sim_tcp, hangup):
    port = _OneClientPort(sim_tcp, hangup_on_close=hangup)
    p = _cli("conform", f"tcp://127.0.0.1:{port.port}", "--json", "--only", ONE_LINK_CHECKS)
    assert p.returncode == 0, p.stdout + p.stderr
    doc = json.loads(p.stdout)
    res = {c["id"]: c for c in doc["checks"]}
    assert port.accepted == 1 and doc["link"]["opened"] == 1
    second = {"session.second-after-close", "session.second-after-vanish"}
    for cid in ("handshake.sync-echo", "handshake.config", "robust.garbage",
                "session.close-stops-sips"):
        assert res[cid]["result"] == "pass", res[cid]
    assert res["session.close-stops-sips"]["figures"]["hung_up"] is hangup
    for cid in second:
        if hangup:   # nothing re-accepts: skipped with the reason
            assert res[cid]["result"] == "skip" and "hung up on CLOSE" in res[cid]["detail"]
        else:        # sessions separated by CLOSE and a new SYNC on the same link
            assert res[cid]["result"] == "pass", res[cid]
    assert doc["link"]["hangups_after_close"] == int(hangup)
