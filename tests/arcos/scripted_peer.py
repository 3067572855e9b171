"""A small scripted ARCOS robot for the client tests (the tests' own fake peer; neither the
simulator nor the real external peers of ``tests/peers/``).

:class:`ScriptedPeer` is sans-IO like the client's :class:`arcos.connection.Connection`:
``receive(data, now)`` takes client bytes, ``output(now)`` returns the bytes due by ``now``,
``next_due()`` says when the next ones fall due. A :class:`PeerScript` describes how it
misbehaves (missing or wrong replies, a stale open session, slowness, silence, hangup).

Three ways to run it:

* :func:`pump` joins a ``Connection`` and a peer in virtual time (deterministic, instant);
* :class:`PeerTransport` is an in-memory ``arcos.transport.Transport`` whose ``read()``
  advances a :class:`FakeClock`, so a whole ``ArcosClient`` runs in virtual time;
* :class:`PeerRunner` serves the peer on a real file descriptor (pty master) or a TCP socket
  in a thread, in real time, for the end-to-end tests.
"""

from __future__ import annotations

import dataclasses
import os
import select
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from powerbot.arcos.codec import Decoder, Packet
from powerbot.arcos.commands import decode_command
from powerbot.arcos.connection import Connection, Event, Send, SetBaud
from powerbot.arcos.constants import BAUD_FOR_CODE, Command
from powerbot.arcos.packets import (
    ConfigPacket,
    Identity,
    Sip,
    encode_config,
    encode_identity,
    encode_sip,
    encode_sync_reply,
)

_START_AT_FIRST_LOOK = float("-inf")


class FakeClock:
    """A manual monotonic clock: ``now()``, ``advance(dt)``, ``sleep(dt)``."""

    def __init__(self, start: float = 1000.0) -> None:
        self.t = start

    def now(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += max(0.0, dt)

    sleep = advance


def make_config(**overrides: object) -> ConfigPacket:
    """A CONFIG like MobileSim's for a PowerBot (spec §6.1 example), fields overridable."""
    base = dict(
        robot_class="Pioneer", subclass="powerbot", serial="SIM", four_mots=0,
        rot_vel_top=360, trans_vel_top=2000, rot_accel_top=300, trans_accel_top=1000,
        pwm_max=400, name="PeerBot", sip_cycle_ms=100, host_baud=0, aux1_baud=0,
        has_gripper=0, front_sonar=1, rear_sonar=1, low_battery_dv=0, rev_count=0,
        watchdog_ms=2000, normal_mpacs=0, stall_val=0, stall_count=0, joy_vel=0,
        joy_rot_vel=0, rot_vel_max=100, trans_vel_max=1000, rot_accel=100, rot_decel=100,
        rot_kp=0, rot_kv=0, rot_ki=0, trans_accel=300, trans_decel=300, trans_kp=0,
        trans_kv=0, trans_ki=0, front_bumps=7, rear_bumps=5, charger=0, sonar_cycle_ms=0,
        auto_baud=0, has_gyro=0, drift_factor=0, aux2_baud=0, aux3_baud=0, ticks_mm=0,
        shutdown_voltage_dv=0, firmware_version="S.0", gyro_cw=0, gyro_ccw=0,
        kinematics_delay_ms=0, lat_vel_top=0, lat_accel_top=0, lat_vel_max=0, lat_accel=0,
        lat_decel=0, powerbot_charge_threshold=0,
    )
    names = {f.name for f in dataclasses.fields(ConfigPacket)}
    base = {k: v for k, v in base.items() if k in names}
    base.update(overrides)
    return ConfigPacket(**base)  # type: ignore[arg-type]


@dataclass
class PeerScript:
    """How the peer behaves. Times are seconds on the peer's clock."""

    name: str = "PeerBot"
    robot_class: str = "Pioneer"
    subclass: str = "powerbot"
    drop_replies: dict[int, int] = field(default_factory=dict)  # SYNC n → first k unanswered
    wrong_id: dict[int, int] = field(default_factory=dict)  # SYNC n → answer id once
    reply_delay_s: float = 0.0  # every reply (sync, CONFIG) comes this late
    stale_open: bool = False  # starts as an open session streaming SIPs
    sip_period_s: float = 0.1
    answer_config: bool = True
    config: ConfigPacket = field(default_factory=make_config)
    silent_from_s: float | None = None  # stop sending anything from this time on
    hangup_at_s: float | None = None  # runners close the link at this time
    hangup_on_close: bool = False  # like MobileSim: CLOSE ends the session and the link
    garbage_only: bool = False  # answer every packet with junk bytes
    reset_at_s: float | None = None  # send a 0xFF reset packet at this time (once)
    honour_hostbaud: bool = True


class ScriptedPeer:
    """Sans-IO server side following a :class:`PeerScript` (see module docstring)."""

    def __init__(self, script: PeerScript | None = None) -> None:
        self.script = script or PeerScript()
        self.decoder = Decoder()
        self.received: list[tuple[float, Packet]] = []  # every client packet, with its time
        self.open = self.script.stale_open
        self.synced = False
        self.enabled = False
        self.baud_requests: list[int] = []
        self.hung_up = False
        self._queue: list[tuple[float, bytes]] = []
        self._drops = dict(self.script.drop_replies)
        self._wrong = dict(self.script.wrong_id)
        # a stale session starts streaming when it first hears or is first asked (time unknown)
        self._next_sip: float | None = _START_AT_FIRST_LOOK if self.open else None
        self._reset_sent = False
        self._seq = 0

    # --- inspection helpers ---------------------------------------------------------------
    def commands(self) -> list[tuple[float, int, int | bytes | None]]:
        """(time, command number, value) of every received client packet."""
        out = []
        for t, pkt in self.received:
            cc = decode_command(pkt)
            out.append((t, cc.cmd, cc.value))
        return out

    def command_numbers(self) -> list[int]:
        return [c for _, c, _ in self.commands()]

    # --- sans-IO --------------------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> None:
        if self._next_sip == _START_AT_FIRST_LOOK:
            self._next_sip = now
        for pkt in self.decoder.feed(data, now):
            self.received.append((now, pkt))
            self._handle(pkt, now)

    def next_due(self) -> float | None:
        cands = [t for t, _ in self._queue]
        if self._next_sip is not None and self._next_sip != _START_AT_FIRST_LOOK:
            cands.append(self._next_sip)
        s = self.script
        if s.reset_at_s is not None and not self._reset_sent:
            cands.append(s.reset_at_s)
        if s.silent_from_s is not None:
            cands = [c for c in cands if c < s.silent_from_s]
        return min(cands) if cands else None

    def output(self, now: float) -> bytes:
        s = self.script
        if s.silent_from_s is not None and now >= s.silent_from_s:
            self._queue.clear()
            self._next_sip = None
            return b""
        if self._next_sip == _START_AT_FIRST_LOOK:
            self._next_sip = now
        out = bytearray()
        if s.reset_at_s is not None and not self._reset_sent and now >= s.reset_at_s:
            self._reset_sent = True
            out += _raw(0xFF)
        while self._next_sip is not None and self._next_sip <= now:
            self._queue.append((self._next_sip, self._sip()))
            self._next_sip += s.sip_period_s
        due = sorted(item for item in self._queue if item[0] <= now)
        self._queue = [item for item in self._queue if item[0] > now]
        for _, b in due:
            out += b
        return bytes(out)

    # --- behaviour ------------------------------------------------------------------------
    def _later(self, now: float, data: bytes) -> None:
        self._queue.append((now + self.script.reply_delay_s, data))

    def _sip(self) -> bytes:
        self._seq += 1
        return encode_sip(Sip(type=0x32, xpos=self._seq, ypos=0, th_counts=0, left_vel=0,
                              right_vel=0, battery_dv=130, flags=1 if self.enabled else 0,
                              grip_state=0, anport=0, analog=0, digin=0xFF, digout=0xFF))

    def _handle(self, pkt: Packet, now: float) -> None:
        s = self.script
        if s.garbage_only:
            self._queue.append((now, b"\x57\x4d\x53\xfa\x00\x13\x37"))
            return
        cmd = pkt.type
        if self.open:
            if cmd == Command.CLOSE:
                self.open = False
                self.synced = False
                self.enabled = False
                self._next_sip = None
                if s.hangup_on_close:
                    self.hung_up = True
            elif cmd == Command.CONFIG and s.answer_config:
                self._later(now, encode_config(s.config))
            elif cmd == Command.ENABLE:
                self.enabled = bool(decode_command(pkt).value)
            elif cmd == Command.HOSTBAUD and s.honour_hostbaud:
                code = decode_command(pkt).value
                if isinstance(code, int) and code in BAUD_FOR_CODE:
                    self.baud_requests.append(BAUD_FOR_CODE[code])
            return
        # wait state: every packet is a sync step (like ARCOS/MobileSim, spec §4.1, §9.2)
        if self.synced and cmd == Command.OPEN:
            self.open = True
            self._next_sip = now + s.sip_period_s
            return
        if cmd not in (0, 1, 2):
            return
        if self._drops.get(cmd, 0) > 0:
            self._drops[cmd] -= 1
            return
        if cmd in self._wrong:
            self._later(now, _raw(self._wrong.pop(cmd)))
            return
        if cmd == 2:
            self.synced = True
            self._later(now, encode_identity(Identity(s.name, s.robot_class, s.subclass)))
        else:
            self._later(now, encode_sync_reply(cmd))


def _raw(ptype: int) -> bytes:
    from powerbot.arcos.codec import encode_packet

    return encode_packet(bytes((ptype,)))


# --- running a Connection against a peer in virtual time ---------------------------------------
def pump(conn: Connection, peer: ScriptedPeer, *, t0: float, until: float,
         stop: Callable[[Event], bool] | None = None,
         tx_log: list[tuple[float, bytes]] | None = None,
         bauds: list[tuple[float, int]] | None = None) -> tuple[float, list[Event]]:
    """Run ``conn`` against ``peer`` from ``t0`` until ``until`` (or ``stop(event)``).

    Returns (final time, all events). ``conn.start`` must already have been called and its
    events handed in via :func:`deliver`.
    """
    now = t0
    events: list[Event] = []
    for _ in range(100_000):
        cands = [c for c in (conn.next_deadline(), peer.next_due()) if c is not None]
        if not cands:
            return until, events
        t_next = min(cands)
        if t_next > until:
            return until, events
        now = max(now, t_next)
        data = peer.output(now)
        evs = conn.receive_data(data, now) if data else conn.tick(now)
        deliver(evs, peer, now, tx_log, bauds)
        events += evs
        if stop is not None and any(stop(e) for e in evs):
            return now, events
        if conn.is_done:
            return now, events
    raise AssertionError("pump did not settle")


def deliver(evs: Iterable[Event], peer: ScriptedPeer, now: float,
            tx_log: list[tuple[float, bytes]] | None = None,
            bauds: list[tuple[float, int]] | None = None) -> None:
    for e in evs:
        if isinstance(e, Send):
            if tx_log is not None:
                tx_log.append((now, e.data))
            peer.receive(e.data, now)
        elif isinstance(e, SetBaud) and bauds is not None:
            bauds.append((now, e.baud))


# --- a whole client in virtual time ----------------------------------------------------------
class PeerTransport:
    """In-memory Transport on a :class:`ScriptedPeer`; ``read()`` advances the FakeClock."""

    def __init__(self, peer: ScriptedPeer, clock: FakeClock, *, is_serial: bool = False,
                 baud: int = 9600) -> None:
        self.peer = peer
        self.clock = clock
        self.url = "peer://scripted"
        self.is_serial = is_serial
        self.baud = baud
        self.writes: list[tuple[float, bytes]] = []
        self.bauds: list[tuple[float, int]] = []
        self.closed = False

    def write(self, data: bytes) -> None:
        from powerbot.arcos.errors import LinkLost

        if self.closed or self.peer.hung_up:
            raise LinkLost("peer transport: peer hung up")
        self.writes.append((self.clock.now(), bytes(data)))
        self.peer.receive(bytes(data), self.clock.now())

    def read(self, timeout_s: float) -> bytes:
        from powerbot.arcos.errors import LinkLost

        s = self.peer.script
        end = self.clock.now() + max(0.0, timeout_s)
        due = self.peer.next_due()
        hangup = s.hangup_at_s
        if self.peer.hung_up or (hangup is not None and hangup <= end
                                 and (due is None or hangup <= due)):
            self.clock.t = max(self.clock.t, hangup if hangup is not None else self.clock.t)
            self.peer.hung_up = True
            raise LinkLost("peer transport: EOF")
        if due is None or due > end:
            self.clock.t = end
            return b""
        self.clock.t = max(self.clock.t, due)
        return self.peer.output(self.clock.now())

    def set_baud(self, baud: int) -> None:
        self.baud = baud
        self.bauds.append((self.clock.now(), baud))

    def close(self) -> None:
        self.closed = True


# --- real-time runners (pty master fd or TCP) ------------------------------------------------
class PeerRunner:
    """Serve a :class:`ScriptedPeer` on a file descriptor or a connected socket, in a thread.

    Times in the script are seconds since :meth:`start`. Use as a context manager.
    """

    def __init__(self, peer: ScriptedPeer, *, fd: int | None = None,
                 listener: socket.socket | None = None) -> None:
        self.peer = peer
        self._fd = fd
        self._listener = listener
        self._sock: socket.socket | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="peer", daemon=True)
        self.t0 = 0.0
        self.error: BaseException | None = None

    def __enter__(self) -> PeerRunner:
        self.t0 = time.monotonic()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        if self._sock is not None:
            self._sock.close()

    def _now(self) -> float:
        return time.monotonic() - self.t0

    def _run(self) -> None:
        try:
            if self._listener is not None:
                self._listener.settimeout(5.0)
                self._sock, _ = self._listener.accept()
                self._sock.setblocking(False)
            self._loop()
        except BaseException as exc:  # noqa: BLE001 - reported by the test via .error
            self.error = exc

    def _loop(self) -> None:
        peer = self.peer
        s = peer.script
        quiet_after_stop = 0
        while quiet_after_stop < 3:  # after stop: drain until 3 quiet polls (client's CLOSE)
            if self._stop.is_set():
                quiet_after_stop += 1
            now = self._now()
            if (s.hangup_at_s is not None and now >= s.hangup_at_s) or peer.hung_up:
                self._hangup()
                return
            due = peer.next_due()
            wait = 0.02 if due is None else min(0.02, max(0.0, due - now))
            src = self._sock if self._sock is not None else self._fd
            r, _, _ = select.select([src], [], [], wait)
            if r:
                try:
                    data = self._sock.recv(4096) if self._sock is not None else os.read(
                        self._fd, 4096)  # type: ignore[arg-type]
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:
                    return
                if not data:
                    return  # client hung up
                quiet_after_stop = 0
                peer.receive(data, self._now())
            out = peer.output(self._now())
            if out:
                try:
                    if self._sock is not None:
                        self._sock.sendall(out)
                    else:
                        os.write(self._fd, out)  # type: ignore[arg-type]
                except OSError:
                    return  # the client went away

    def _hangup(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        elif self._fd is not None:
            os.close(self._fd)
            self._fd = None
