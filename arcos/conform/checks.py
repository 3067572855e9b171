"""The checks. Each drives bytes through the :class:`~arcos.conform.bench.Bench` and judges the
timestamped packets it collects; none does I/O by itself (see ``docs/conform.md``).

Sections (``§``) are those of the protocol reference, ``arcos-protocol.md``. Tolerances are
named constants below so that a report can be argued about.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from itertools import pairwise

from .. import commands as cmds
from ..angles import wrap_angle
from ..codec import Decoder
from ..constants import SIP_TYPES, Command, PacketType
from ..packets import ConfigPacket, Identity, decode_packet
from ..units import RobotState
from .bench import Bench, MotionLimits, Rx, Session
from .core import (
    PHASE_CLOSE,
    PHASE_MALFORMED,
    PHASE_RESYNC,
    ConformError,
    Figure,
    Level,
    Outcome,
    check,
    median,
    percentile,
)

MUST, SHOULD, MAY = Level.MUST, Level.SHOULD, Level.MAY

PERIOD_TOL = 0.10          # median SIP period within ±10 % of CONFIG SipCycle
GAP_LIMIT_CYCLES = 2.0     # ARIA warns when no SIP arrives within 2 cycles (§8)
P99_LIMIT_CYCLES = 1.5
SPEED_TOL = 0.15           # reached speed within ±15 % of the command (+ 5 mm/s or 1 deg/s)
LATENCY_LIMIT_CYCLES = 3.0 # the first SIP showing the response, in SIP cycles
HEADING_TOL_RAD = math.radians(2.0)
MOVE_TOL_M = 0.01
ACCEL_TOL = 0.30           # measured accel/decel within ±30 % of SETA/SETRA
STILL_FRACTION = 0.25      # "did not move": wheels below 25 % of the commanded speed
SIP_TAIL_BOUNDARIES = (0, 5, 7, 8, 10, 12, 14, 15, 16, 20, 24)  # §5.2 optional groups
SIP_FIXED_PAYLOAD = 19     # XPOS .. SONAR COUNT, after the type byte
MAX_SEND_PACKET = 200      # §1.2: servers should emit packets of at most 200 bytes
SYNC_WINDOW_S = 1.0        # how long a reply to SYNC0 is waited for
REST_FRACTION = 0.15       # "at rest": wheels below 15 % of the test speed (5 mm/s at least;
                           # wheel speeds read from encoders jitter by a few mm/s at rest)


def _bad_checksum(pkt: bytes) -> bytes:
    """``pkt`` with its checksum spoiled (both bytes flipped by 0x5A)."""
    return pkt[:-2] + bytes((pkt[-2] ^ 0x5A, pkt[-1] ^ 0x5A))


def _wheel(st: RobotState) -> float:
    return max(abs(st.left_m_s), abs(st.right_m_s))


def _states(rxs: Sequence[Rx]) -> list[RobotState]:
    return [rx.state for rx in rxs if rx.state is not None]


def _sips(rxs: Sequence[Rx]) -> list[Rx]:
    return [rx for rx in rxs if rx.is_sip]


def _ms(s: float) -> float:
    return round(s * 1000.0, 1)


def _rest(m: MotionLimits) -> float:
    return max(0.005, REST_FRACTION * m.v_m_s)


def _need_motion(b: Bench) -> MotionLimits:
    m = b.motion_limits()
    if m is None:
        raise ConformError("no motion limits", expected="CONFIG speed limits", found=None)
    return m


def _first(states: Sequence[RobotState], pred: Callable[[RobotState], bool]
           ) -> RobotState | None:
    return next((s for s in states if pred(s)), None)


def _tail_median(states: Sequence[RobotState], key: Callable[[RobotState], float],
                 window_s: float) -> float:
    if not states:
        return math.nan
    t_end = states[-1].t_s
    return median([key(s) for s in states if s.t_s >= t_end - window_s])


def _th_raw(st: RobotState, b: Bench) -> float:
    """Heading in the robot's own THPOS frame (rad): what HEAD is interpreted in (§5.3)."""
    sip = st.sip
    ac = b.params.angle_conv_rad if b.params else 2 * math.pi / 4096
    return wrap_angle((sip.th_counts if sip else 0) * ac)


def _speed_ok(reached: float, target: float, floor: float) -> bool:
    return abs(reached - target) <= SPEED_TOL * abs(target) + floor


def _stream(b: Bench, seconds: float = 3.0) -> list[Rx]:
    """A shared sample of the SIP stream of a fresh session (cached for the SIP checks)."""
    key = f"stream{seconds}"
    if key not in b.cache:
        with b.session() as s:
            b.cache[key] = s.collect(seconds)
    return b.cache[key]


# ============================================================================ handshake §4

def _first_handshake(b: Bench) -> tuple[dict[str, tuple[float, Rx | None]], list[Rx]]:
    """The run's first handshake, ARIA's own sequence sent by the client on the held link:
    for SYNC0, SYNC1, SYNC2 (of the attempt that reached SYNC2's reply) and OPEN, the send
    time and the first packet after it; and every packet received after OPEN."""
    recs = b.first_session
    sent: list[tuple[str, float, int]] = []      # (name, t, index)
    for i, r in enumerate(recs):
        if r.kind != "tx":
            continue
        for pkt in Decoder(inter_byte_timeout_s=math.inf).feed(r.raw, r.t):
            if pkt.type in (0, 1, 2) and not pkt.payload:
                sent.append((f"SYNC{pkt.type}", r.t, i))
            elif pkt.type == Command.OPEN:
                sent.append(("OPEN", r.t, i))

    def reply(i: int) -> Rx | None:
        r = next((x for x in recs[i + 1:] if x.kind == "rx"), None)
        if r is None:
            return None
        pkt = Decoder(inter_byte_timeout_s=math.inf).feed(r.raw, r.t)[0]
        return Rx(r.t, pkt, decode_packet(pkt))

    out: dict[str, tuple[float, Rx | None]] = {}
    want = ["OPEN", "SYNC2", "SYNC1", "SYNC0"]   # the last of each, walking back from OPEN
    limit = len(recs)
    for name, t, i in reversed(sent):
        if want and name == want[0] and i < limit:
            out[name] = (t, reply(i))
            want.pop(0)
            limit = i
    after: list[Rx] = []
    if "OPEN" in out:
        t_open = out["OPEN"][0]
        for r in recs:
            if r.kind == "rx" and r.t >= t_open:
                pkt = Decoder(inter_byte_timeout_s=math.inf).feed(r.raw, r.t)[0]
                after.append(Rx(r.t, pkt, decode_packet(pkt)))
    return out, after


@check("handshake.sync-echo", "SYNC0 and SYNC1 are echoed verbatim", "§4.1", MUST)
def sync_echo(b: Bench) -> Outcome:
    """Judged on the run's first handshake (ARIA's SYNC0, SYNC1, SYNC2, OPEN(1), sent by the
    client): a server that serves one handshake per link (AMRISim) is judged too."""
    hs, _ = _first_handshake(b)
    lat = []
    for n in (0, 1):
        t, rx = hs.get(f"SYNC{n}", (0.0, None))
        want = cmds.encode_command(n)
        if f"SYNC{n}" not in hs:
            return Outcome.errored(f"the run's first handshake sent no SYNC{n}")
        if rx is None:
            return Outcome.failed(f"no reply to SYNC{n}")
        if rx.packet.raw != want:
            return Outcome.failed(f"SYNC{n} answered with {rx.packet.raw.hex(' ')}, "
                                  f"expected {want.hex(' ')}")
        lat.append(rx.t - t)
    return Outcome.passed(f"echoed in {_ms(lat[0]):g} / {_ms(lat[1]):g} ms (the run's first "
                          "handshake)", sync0_ms=_ms(lat[0]), sync1_ms=_ms(lat[1]))


@check("handshake.identity", "SYNC2 is answered with name, class and subclass", "§4.1", MUST)
def identity(b: Bench) -> Outcome:
    hs, _ = _first_handshake(b)
    if "SYNC2" not in hs:
        return Outcome.errored("the run's first handshake sent no SYNC2")
    t, rx = hs["SYNC2"]
    if rx is None:
        return Outcome.failed("no reply to SYNC2")
    if rx.type != 2 or not isinstance(rx.decoded, Identity):
        return Outcome.failed(f"SYNC2 answered with a packet of type 0x{rx.type:02X}")
    ident = rx.decoded
    nuls = rx.packet.payload.count(0)
    ok = bool(ident.name and ident.robot_class and ident.subclass) and nuls >= 3
    return Outcome.judge(
        ok, f"{ident.name!r} / {ident.robot_class!r} / {ident.subclass!r} in "
            f"{_ms(rx.t - t):g} ms" + ("" if ok else
                                      f" (expected three non-empty NUL-terminated "
                                      f"strings, found {nuls} NULs)"),
        name=ident.name, robot_class=ident.robot_class, subclass=ident.subclass,
        latency_ms=_ms(rx.t - t))


@check("handshake.sync-retry", "a lost SYNC reply is retried from SYNC0", "§4.2", MUST,
       phase=PHASE_RESYNC)
def sync_retry(b: Bench) -> Outcome:
    """ARIA, missing a reply, waits and starts again at SYNC0 (§4.2 step 2): the robot must
    answer a repeated SYNC0, and a SYNC0 after SYNC1/SYNC2 (identity reply "lost")."""
    with b.raw() as link:
        steps: list[str] = []
        for n, ignore in ((0, True), (0, False), (1, False), (2, True)):
            rx, _ = link.sync(n)
            if rx is None or rx.type != n:
                found = "nothing" if rx is None else f"type 0x{rx.type:02X}"
                return Outcome.failed(f"after {' '.join(steps) or 'start'}: SYNC{n} answered "
                                      f"with {found}")
            steps.append(f"SYNC{n}" + ("(lost)" if ignore else ""))
            if ignore:
                link.collect(0.5)   # the client waits for the reply it never saw
        ident = link.handshake()
        if ident is None:
            return Outcome.failed("after a lost SYNC2 reply, SYNC0-SYNC2 did not complete again")
        return Outcome.passed("repeated SYNC0 and a restart after a lost SYNC2 reply answered",
                              steps=" ".join(steps))


def _open_check(b: Bench, arg: int | None) -> Outcome:
    with b.raw() as link:
        if link.handshake() is None:
            return Outcome.errored("SYNC0-SYNC2 did not complete")
        link.collect(0.1)
        t = link.send(cmds.open_(arg), "OPEN")
        got = link.collect(1.0 + 2 * b.sip_cycle_s, until=lambda rx: rx.is_sip)
        sips = _sips(got)
        form = "bare OPEN" if arg is None else f"OPEN({arg})"
        if not sips:
            return Outcome.failed(f"no SIP within {1.0 + 2 * b.sip_cycle_s:.1f} s of {form}")
        return Outcome.passed(f"first SIP {_ms(sips[0].t - t):g} ms after {form}",
                              first_sip_ms=_ms(sips[0].t - t))


@check("handshake.open-int", "OPEN with an int argument (as ARIA sends it) starts SIPs",
       "§4.2", MUST)
def open_int(b: Bench) -> Outcome:
    """Judged on the run's first handshake, whose OPEN is ARIA's OPEN(1)."""
    hs, after = _first_handshake(b)
    if "OPEN" not in hs:
        return Outcome.errored("the run's first handshake sent no OPEN")
    t, _ = hs["OPEN"]
    sips = _sips(after)
    limit = 1.0 + 2 * b.sip_cycle_s
    if not sips or sips[0].t - t > limit:
        return Outcome.failed(f"no SIP within {limit:.1f} s of OPEN(1)")
    return Outcome.passed(f"first SIP {_ms(sips[0].t - t):g} ms after OPEN(1) (the run's "
                          "first handshake)", first_sip_ms=_ms(sips[0].t - t))


@check("handshake.open-bare", "OPEN without argument (manual form, p2os) starts SIPs",
       "§2, §4.1", SHOULD, phase=PHASE_RESYNC)
def open_bare(b: Bench) -> Outcome:
    return _open_check(b, None)


@check("handshake.stale-session", "SIPs before SYNC (stale session) are ended by CLOSE",
       "§4.4", MUST, phase=PHASE_RESYNC)
def stale_session(b: Bench) -> Outcome:
    """A client opens a session and vanishes without CLOSE: emulated on the held link by
    going silent past the watchdog; then a new client's SYNC0 must meet SIPs, CLOSE(1) must
    stop them and a handshake must follow."""
    cyc = b.sip_cycle_s
    with b.raw() as link:
        if link.handshake() is None:
            return Outcome.errored("SYNC0-SYNC2 did not complete")
        link.send(cmds.open_(1), "OPEN")
        if not _sips(link.collect(1.0, until=lambda rx: rx.is_sip)):
            return Outcome.errored("no SIP after OPEN(1)")
        quiet = link.vanish()         # no stop, no CLOSE: silent past the watchdog
        t0 = link.send(cmds.sync0(), "SYNC0")
        got = link.collect(SYNC_WINDOW_S, until=lambda rx: rx.type == 0)
        if link.eof:
            return Outcome.failed("the link hung up on SYNC0")
        if got and got[0].type == 0 and not _sips(got):
            ident = link.handshake()
            return Outcome.judge(ident is not None,
                                 f"the robot ended the session after {quiet:.1f} s of client "
                                 "silence; SYNC0 echoed at once" if ident else
                                 "SYNC0 echoed but the handshake did not complete",
                                 stale=False)
        if not _sips(got):
            return Outcome.failed("neither a SIP nor an echo answered SYNC0 within 1 s")
        link.opened = True            # a session is open: if we fail, stop it properly
        tc = link.send(cmds.close(1), "CLOSE")
        link.closed = True
        after = link.collect(0.5)
        late = [rx for rx in after if rx.is_sip and rx.t > tc + 1.5 * cyc]
        if late:
            return Outcome.failed(f"SIPs went on {_ms(late[-1].t - tc):g} ms after CLOSE(1)",
                                  late_sips=len(late))
        ident = link.handshake()
        return Outcome.judge(
            ident is not None,
            f"after {quiet:.1f} s of silence SIPs answered SYNC0 ({_ms(got[0].t - t0):g} ms); "
            "CLOSE(1) stopped them; " + ("re-synced" if ident else
                                         "but SYNC0-SYNC2 then failed"), stale=True)


@check("handshake.config", "CONFIG is answered, with fields sane against the parameter file",
       "§6.1", MUST)
def config(b: Bench) -> Outcome:  # noqa: C901 - one test per CONFIG field
    with b.session() as s:
        t = s.send(cmds.config_request(1), "CONFIG")
        got = s.collect(1.0, until=lambda rx: rx.type == PacketType.CONFIG)
        cfgs = [rx for rx in got if isinstance(rx.decoded, ConfigPacket)]
        if not cfgs:
            return Outcome.failed("no CONFIG (0x20) within 1 s of CONFIG(1)")
        cfg = cfgs[0].decoded
        assert isinstance(cfg, ConfigPacket)
        lat = cfgs[0].t - t
        problems: list[str] = []
        ident = b.identity
        if ident is not None:
            if (cfg.robot_class or "").lower() != ident.robot_class.lower():
                problems.append(f"class {cfg.robot_class!r} != SYNC2 {ident.robot_class!r}")
            if (cfg.subclass or "").lower() != ident.subclass.lower():
                problems.append(f"subclass {cfg.subclass!r} != SYNC2 {ident.subclass!r}")
        tops = {"trans_vel_top": cfg.trans_vel_top, "rot_vel_top": cfg.rot_vel_top,
                "trans_accel_top": cfg.trans_accel_top, "rot_accel_top": cfg.rot_accel_top}
        for f, v in tops.items():
            if not v:
                problems.append(f"{f} is {v} (ARIA would cap every motion at 0)")
        if cfg.trans_vel_max and cfg.trans_vel_top and cfg.trans_vel_max > cfg.trans_vel_top:
            problems.append(f"trans_vel_max {cfg.trans_vel_max} > top {cfg.trans_vel_top}")
        if cfg.rot_vel_max and cfg.rot_vel_top and cfg.rot_vel_max > cfg.rot_vel_top:
            problems.append(f"rot_vel_max {cfg.rot_vel_max} > top {cfg.rot_vel_top}")
        if not cfg.sip_cycle_ms:
            problems.append("sip_cycle_ms is 0")
        if not cfg.watchdog_ms:
            problems.append("watchdog_ms is 0")
        p = b.params
        note = ""
        if p is not None:
            if ident is not None and p.subclass != ident.subclass.lower():
                note = f"; no parameter file for {ident.subclass!r}, compared with {p.subclass!r}"
            if p.front_bumpers and cfg.front_bumps and cfg.front_bumps != p.num_front_bumpers:
                problems.append(f"front_bumps {cfg.front_bumps} != param file "
                                f"{p.num_front_bumpers}")
            if p.rear_bumpers and cfg.rear_bumps and cfg.rear_bumps != p.num_rear_bumpers:
                problems.append(f"rear_bumps {cfg.rear_bumps} != param file "
                                f"{p.num_rear_bumpers}")
        figs: dict[str, Figure] = {
            "latency_ms": _ms(lat), "sip_cycle_ms": cfg.sip_cycle_ms,
            "watchdog_ms": cfg.watchdog_ms, "trans_vel_top": cfg.trans_vel_top,
            "rot_vel_top": cfg.rot_vel_top, "trans_vel_max": cfg.trans_vel_max,
            "rot_vel_max": cfg.rot_vel_max, "auto_baud": cfg.auto_baud,
            "serial": cfg.serial, "firmware": cfg.firmware_version}
        if problems:
            return Outcome.failed("; ".join(problems), **figs)
        return Outcome.passed(f"in {_ms(lat):g} ms: SipCycle {cfg.sip_cycle_ms} ms, watchdog "
                              f"{cfg.watchdog_ms} ms, tops {cfg.trans_vel_top} mm/s "
                              f"{cfg.rot_vel_top} deg/s" + note, **figs)


@check("handshake.config-bare", "CONFIG without argument (manual form) is answered too",
       "§3 (18), §2", SHOULD)
def config_bare(b: Bench) -> Outcome:
    with b.session() as s:
        t = s.send(cmds.config_request(None), "CONFIG")
        got = s.collect(1.0, until=lambda rx: rx.type == PacketType.CONFIG)
        cfg = [rx for rx in got if rx.type == PacketType.CONFIG]
        return Outcome.judge(bool(cfg), f"answered in {_ms(cfg[0].t - t):g} ms" if cfg else
                             "no CONFIG (0x20) within 1 s of a bare CONFIG",
                             latency_ms=_ms(cfg[0].t - t) if cfg else None)


@check("handshake.hostbaud", "HOSTBAUD switches the serial line after CONFIG", "§4.2, §4.5",
       SHOULD, serial_only=True)
def hostbaud(b: Bench) -> Outcome:
    cfg, p = b.config, b.params
    if cfg is None or cfg.auto_baud != 2:
        return Outcome.skipped(f"the robot does not offer auto-baud (CONFIG AutoBaud = "
                               f"{cfg.auto_baud if cfg else 'no CONFIG'})")
    if p is None or not p.switch_to_baud:
        return Outcome.skipped("the parameter file asks for no baud switch")
    with b.session() as s:
        baud = s.client.baud
        n = len(_sips(s.collect(0.5)))
        ok = baud == p.switch_to_baud and n >= 3
        return Outcome.judge(ok, f"line at {baud} baud after the handshake "
                                 f"(asked {p.switch_to_baud}), {n} SIPs in 0.5 s",
                             baud=baud, sips=n)


# ============================================================================ SIP stream §5, §8

@check("sip.period", "SIP period and jitter against the CONFIG SipCycle", "§8", MUST)
def sip_period(b: Bench) -> Outcome:
    sips = _sips(_stream(b))
    cyc = b.sip_cycle_s
    if len(sips) < 5:
        return Outcome.failed(f"only {len(sips)} SIPs in 3 s")
    dts = [y.t - x.t for x, y in pairwise(sips)]
    med, p99, mx = median(dts), percentile(dts, 0.99), max(dts)
    jit = percentile([abs(d - med) for d in dts], 0.99)
    figs: dict[str, Figure] = {
        "sips": len(sips), "cycle_ms": _ms(cyc), "median_ms": _ms(med), "p99_ms": _ms(p99),
        "max_ms": _ms(mx), "jitter_p99_ms": _ms(jit)}
    ok = abs(med - cyc) <= PERIOD_TOL * cyc and p99 <= P99_LIMIT_CYCLES * cyc \
        and mx <= GAP_LIMIT_CYCLES * cyc
    return Outcome.judge(ok, f"median {_ms(med):g} ms (SipCycle {_ms(cyc):g}), p99 "
                             f"{_ms(p99):g} ms, max {_ms(mx):g} ms over {len(sips)} SIPs", **figs)


def _tail_problem(sip_rx: Rx, sonar_num: int) -> str | None:
    pkt = sip_rx.packet
    if pkt.type not in SIP_TYPES:
        return f"type 0x{pkt.type:02X}"
    pl = pkt.payload
    if len(pl) < SIP_FIXED_PAYLOAD:
        return f"{len(pl) + 1}-byte body, shorter than the fixed part"
    n = pl[SIP_FIXED_PAYLOAD - 1]
    tail = len(pl) - SIP_FIXED_PAYLOAD - 3 * n
    if tail < 0:
        return f"sonar count {n} but room for {(len(pl) - SIP_FIXED_PAYLOAD) // 3} readings"
    if tail < SIP_TAIL_BOUNDARIES[-1] and tail not in SIP_TAIL_BOUNDARIES:
        return f"optional tail of {tail} bytes ends inside a field group"
    nums = [pl[SIP_FIXED_PAYLOAD + 3 * i] for i in range(n)]
    if sonar_num and any(x >= sonar_num for x in nums):
        return f"sonar number {max(nums)} >= SonarNum {sonar_num}"
    return None


@check("sip.layout", "SIP type, length and sonar count agree with the layout", "§5.1, §5.2",
       MUST)
def sip_layout(b: Bench) -> Outcome:
    sips = _sips(_stream(b))
    if not sips:
        return Outcome.failed("no SIP in 3 s")
    sonar_num = b.params.sonar_num if b.params else 0
    for rx in sips:
        prob = _tail_problem(rx, sonar_num)
        if prob is not None:
            return Outcome.failed(f"SIP at +{rx.t - sips[0].t:.2f} s: {prob}")
    lens = sorted({len(rx.packet.raw) for rx in sips})
    types = sorted({f"0x{rx.type:02X}" for rx in sips})
    tails = sorted({len(rx.packet.payload) - SIP_FIXED_PAYLOAD - 3 * rx.packet.payload[18]
                    for rx in sips})
    return Outcome.passed(f"{len(sips)} SIPs, types {','.join(types)}, {lens[0]}-{lens[-1]} "
                          f"bytes, optional tail {tails[0]}-{tails[-1]} bytes",
                          sips=len(sips), bytes_min=lens[0], bytes_max=lens[-1],
                          tail_bytes=tails[-1])


@check("sip.size", "server packets are at most 200 bytes", "§1.2", SHOULD)
def sip_size(b: Bench) -> Outcome:
    rxs = _stream(b)
    if not rxs:
        return Outcome.failed("no packet in 3 s")
    big = max(len(rx.packet.raw) for rx in rxs)
    return Outcome.judge(big <= MAX_SEND_PACKET, f"largest packet {big} bytes",
                         max_bytes=big)


@check("sip.heading-range", "THPOS stays within one revolution", "§5.3", MUST)
def heading_range(b: Bench) -> Outcome:
    sips = [rx.sip for rx in _stream(b) if rx.sip is not None]
    if not sips:
        return Outcome.failed("no SIP in 3 s")
    ac = b.params.angle_conv_rad if b.params else 2 * math.pi / 4096
    th = [s.th_counts for s in sips]
    lo, hi = min(th) * ac, max(th) * ac
    ok = lo >= -math.pi - 0.01 and hi <= 2 * math.pi + 0.01
    return Outcome.judge(ok, f"THPOS {min(th)}..{max(th)} counts "
                             f"({math.degrees(lo):.1f}..{math.degrees(hi):.1f} deg)",
                         th_min_counts=min(th), th_max_counts=max(th))


@check("sip.heading-wrap", "heading wraps at ±180° without a jump over a full turn", "§5.3",
       SHOULD, motion="turns in place one full revolution at up to 45 deg/s")
def heading_wrap(b: Bench) -> Outcome:
    m = _need_motion(b)
    w = min(math.radians(45.0), 0.5 * m.w_max_rad_s)
    cyc = b.sip_cycle_s
    with b.session(enable=True) as s:
        s.send(cmds.rvel(w), "RVEL")
        start = s.state
        th0 = start.th_unwrapped_rad if start else 0.0
        got = s.collect(2 * math.pi / w + 5.0, until=lambda rx: rx.state is not None and
                        rx.state.th_unwrapped_rad - th0 >= 2 * math.pi + math.radians(5))
        s.send(cmds.rvel(0.0), "RVEL")
        s.wait_state(lambda st: abs(st.w_rad_s) < 0.01, 3.0)
        sips = [rx.sip for rx in got if rx.sip is not None]
        if len(sips) < 3:
            return Outcome.failed("too few SIPs while turning")
        ac = b.params.angle_conv_rad if b.params else 2 * math.pi / 4096
        turn = _states(got)[-1].th_unwrapped_rad - th0
        steps = [math.degrees(abs(wrap_angle((y.th_counts - x.th_counts) * ac)))
                 for x, y in pairwise(sips)]
        wraps = sum(1 for x, y in pairwise(sips)
                    if abs(y.th_counts - x.th_counts) * ac > math.pi)
        th = [x.th_counts for x in sips]
        in_range = min(th) * ac >= -math.pi - 0.01 and max(th) * ac <= 2 * math.pi + 0.01
        step_lim = math.degrees(w * cyc) * 2.0 + 2.0
        ok = in_range and wraps >= 1 and max(steps) <= step_lim and turn >= 2 * math.pi
        return Outcome.judge(ok, f"turned {math.degrees(turn):.0f} deg, {wraps} wrap(s), "
                                 f"largest step {max(steps):.1f} deg (limit {step_lim:.1f}), "
                                 f"THPOS {min(th)}..{max(th)}",
                             turn_deg=math.degrees(turn), wraps=wraps,
                             max_step_deg=max(steps), th_min_counts=min(th),
                             th_max_counts=max(th))


@check("sip.position-wrap", "15-bit XPOS/YPOS wrap without a jump over a long drive", "§5.3",
       SHOULD, motion="drives straight until XPOS wraps (about 19 m on a PowerBot) at up to "
                      "1 m/s", long_drive=True)
def position_wrap(b: Bench) -> Outcome:
    m = _need_motion(b)
    v = min(1.0, 0.8 * m.v_max_m_s)
    dist_mm = b.params.dist_conv_mm if b.params else 1.0
    span_m = 32768 * dist_mm / 1000.0
    with b.session(enable=True) as s:
        s.send(cmds.head(0.0), "HEAD")
        s.wait_state(lambda st: abs(_th_raw(st, b)) < math.radians(1) and
                     abs(st.w_rad_s) < 0.01, 20.0)
        s.send(cmds.head(0.0) + cmds.vel(v), "HEAD+VEL")
        seen: list[int] = []
        got = s.collect(span_m / v + 10.0, until=lambda rx: _wrapped(rx, seen))
        s.send(cmds.vel(0.0), "VEL")
        s.wait_state(lambda st: _wheel(st) < 0.005, 10.0)
    return _judge_wrap(got, dist_mm)


def _wrapped(rx: Rx, seen: list[int]) -> bool:
    sip = rx.sip
    if sip is None:
        return False
    x = sip.xpos & 0x7FFF
    wrapped = bool(seen) and seen[-1] - x > 0x4000
    seen.append(x)
    return wrapped


def _judge_wrap(got: Sequence[Rx], dist_mm: float) -> Outcome:
    sips = [rx.sip for rx in got if rx.sip is not None]
    if len(sips) < 3:
        return Outcome.failed("too few SIPs while driving")
    xs = [s.xpos & 0x7FFF for s in sips]
    steps = []
    wraps = 0
    for a, c in pairwise(xs):
        d = c - a
        if d < -0x4000:
            d += 0x8000
            wraps += 1
        elif d > 0x4000:
            d -= 0x8000
        steps.append(d)
    states = _states(got)
    # distance two ways: the unwrapped counter, and the integral of the SIP speeds
    counted = sum(steps) * dist_mm / 1000.0
    integ = sum(0.5 * (x.v_m_s + y.v_m_s) * (y.t_s - x.t_s)
                for x, y in pairwise(states))
    big = max(abs(d) for d in steps)
    ok = wraps >= 1 and big < 4096 and abs(counted - integ) <= 0.02 * abs(integ) + 0.05
    return Outcome.judge(ok, f"{wraps} wrap(s) over {counted:.2f} m (speeds integrate to "
                             f"{integ:.2f} m), largest step {big} counts",
                         wraps=wraps, distance_m=counted, integrated_m=integ, max_step=big)


ODOMETRY_TOL = 0.05        # counted distance / turn within 5 % of the integrated speeds


def _integral(states: Sequence[RobotState], key: Callable[[RobotState], float]) -> float:
    return sum(0.5 * (key(x) + key(y)) * (y.t_s - x.t_s)
               for x, y in pairwise(states))


@check("sip.odometry-scale", "XPOS/YPOS and THPOS agree with the reported wheel speeds",
       "§5.2, §5.3, §7", SHOULD, motion="drives 0.10 m/s for 1.5 s, then turns 15 deg/s for "
                                        "1.5 s")
def odometry_scale(b: Bench) -> Outcome:
    """The conversion factors of the claimed subclass must fit both the position counters and
    the speeds: a firmware that encodes with another DistConvFactor fails here."""
    m = _need_motion(b)
    with b.session(enable=True) as s:
        s.send(cmds.vel(m.v_m_s) + cmds.rvel(0.0), "VEL+RVEL")
        drive = s.sips(1.5)
        s.send(cmds.vel(0.0), "VEL")
        s.wait_state(lambda x: _wheel(x) < _rest(m), 3.0)
        s.send(cmds.rvel(m.w_rad_s), "RVEL")
        turn = s.sips(1.5)
        s.send(cmds.rvel(0.0), "RVEL")
    if len(drive) < 5 or len(turn) < 5:
        return Outcome.failed("too few SIPs while moving")
    counted = sum(math.hypot(y.x_m - x.x_m, y.y_m - x.y_m)
                  for x, y in pairwise(drive))
    integ = _integral(drive, lambda x: x.v_m_s)
    turned = turn[-1].th_unwrapped_rad - turn[0].th_unwrapped_rad
    w_integ = _integral(turn, lambda x: x.w_rad_s)
    ok_d = abs(counted - integ) <= ODOMETRY_TOL * abs(integ) + 0.005
    ok_t = abs(turned - w_integ) <= ODOMETRY_TOL * abs(w_integ) + math.radians(0.5)
    return Outcome.judge(ok_d and ok_t,
                         f"counters {counted * 1000:.0f} mm vs speeds {integ * 1000:.0f} mm; "
                         f"THPOS {math.degrees(turned):.1f} deg vs ROTVEL "
                         f"{math.degrees(w_integ):.1f} deg",
                         counted_mm=round(counted * 1000, 1), integrated_mm=round(integ * 1000, 1),
                         turned_deg=round(math.degrees(turned), 2),
                         integrated_deg=round(math.degrees(w_integ), 2))


# ============================================================================ robustness §1

@check("robust.bad-checksum-close", "a CLOSE with a bad checksum is ignored", "§1.3", MUST,
       phase=PHASE_MALFORMED)
def bad_checksum_close(b: Bench) -> Outcome:
    cyc = b.sip_cycle_s
    with b.session() as s:
        t = s.send(_bad_checksum(cmds.close(1)), "CLOSE(bad checksum)")
        n = len(_sips(s.collect(1.0)))
        ok = n >= int(0.7 / cyc)
        return Outcome.judge(ok, f"{n} SIPs in the 1 s after a bad-checksum CLOSE(1)"
                             + ("" if ok else " (the robot obeyed it)"), sips=n,
                             sent_at=round(t, 3))


@check("robust.bad-checksum-vel", "a VEL with a bad checksum does not move the robot", "§1.3",
       MUST, motion="enables the motors; the robot must not move (a VEL 0.10 m/s with a bad "
                    "checksum is sent)", phase=PHASE_MALFORMED)
def bad_checksum_vel(b: Bench) -> Outcome:
    m = _need_motion(b)
    with b.session(enable=True) as s:
        s.send(_bad_checksum(cmds.vel(m.v_m_s)), "VEL(bad checksum)")
        sts = s.sips(1.0)
        top = max((_wheel(x) for x in sts), default=0.0)
        ok = bool(sts) and top < STILL_FRACTION * m.v_m_s
        return Outcome.judge(ok, f"wheels at most {top * 1000:.0f} mm/s in the 1 s after a "
                                 f"bad-checksum VEL {m.v_m_s * 1000:.0f} mm/s",
                             max_wheel_mm_s=round(top * 1000, 1))


def _still_alive(s: Session, what: str, *, retry_s: float = 0.2,
                 limit_s: float = 1.0, t0: float | None = None) -> Outcome:
    """Send CONFIG(1) every ``retry_s`` until a CONFIG comes back (≤ ``limit_s``)."""
    start = s.bench.clock.now() if t0 is None else t0
    end = start + limit_s
    while s.bench.clock.now() < end:
        s.send(cmds.config_request(1), "CONFIG")
        got = s.collect(min(retry_s, end - s.bench.clock.now()),
                        until=lambda rx: rx.type == PacketType.CONFIG)
        cfg = [rx for rx in got if rx.type == PacketType.CONFIG]
        if cfg:
            n = len(_sips(s.collect(3 * s.bench.sip_cycle_s)))
            ok = n >= 1
            return Outcome.judge(ok, f"CONFIG answered {_ms(cfg[0].t - start):g} ms after "
                                     f"{what}; SIPs {'go on' if ok else 'stopped'}",
                                 recovery_ms=_ms(cfg[0].t - start))
    return Outcome.failed(f"no CONFIG reply within {limit_s:g} s after {what}")


@check("robust.garbage", "garbage between packets is survived", "§1.4, §9.6", MUST,
       phase=PHASE_MALFORMED)
def garbage(b: Bench) -> Outcome:
    junk = (b"WMS2\r" + bytes(range(0x40, 0x60)) + b"\xfa\x00\xfa\xfa\xfb\x03\x00\xff\xff"
            + b"\xfb\xfa" + bytes(17))
    with b.session() as s:
        t = s.send(junk, "garbage")
        s.collect(0.05)
        return _still_alive(s, f"{len(junk)} bytes of garbage", t0=t)


@check("robust.split-packet", "a packet arriving one byte at a time is read", "§1.4", MUST,
       phase=PHASE_MALFORMED)
def split_packet(b: Bench) -> Outcome:
    """Serial bytes arrive one by one: 9 writes of one byte, 10 ms apart (under ARIA's
    100 ms inter-byte limit), must make one CONFIG request."""
    with b.session() as s:
        pkt = cmds.config_request(1)
        t = b.clock.now()
        i0 = len(s.received)
        for i in range(len(pkt)):
            s.send(pkt[i:i + 1], "CONFIG byte")
            s.collect(0.01)
        if not any(rx.type == PacketType.CONFIG for rx in s.received[i0:]):
            s.collect(1.0, until=lambda rx: rx.type == PacketType.CONFIG)
        cfg = [rx for rx in s.received[i0:] if rx.type == PacketType.CONFIG]
        return Outcome.judge(bool(cfg), f"CONFIG answered {_ms(cfg[0].t - t):g} ms after the "
                                        "first of 9 single-byte writes" if cfg else
                             "no CONFIG within 1 s of a CONFIG(1) written byte by byte",
                             latency_ms=_ms(cfg[0].t - t) if cfg else None)


@check("robust.back-to-back", "eight packets in one write are all read", "§8", MUST,
       phase=PHASE_MALFORMED)
def back_to_back(b: Bench) -> Outcome:
    """ARIA can send 6-8 packets back to back in one cycle (§8): SONAR 0, six PULSEs and a
    CONFIG(1) in one write must give a CONFIG and switch the sonar off."""
    cyc = b.sip_cycle_s
    with b.session() as s:
        t = s.send(cmds.sonar(False) + cmds.pulse() * 6 + cmds.config_request(1),
                   "SONAR 0 + 6 PULSE + CONFIG")
        got = s.collect(1.0, until=lambda rx: rx.type == PacketType.CONFIG)
        cfg = [rx for rx in got if rx.type == PacketType.CONFIG]
        off = s.wait_state(lambda x: not x.sonar_enabled, 5 * cyc)
        s.send(cmds.sonar(True), "SONAR 1")
        s.wait_state(lambda x: x.sonar_enabled, 5 * cyc)
    if not cfg:
        return Outcome.failed("no CONFIG within 1 s: the last of 8 packets in one write was lost")
    if off is None:
        return Outcome.failed("CONFIG answered but SONAR 0, the first packet of the write, "
                              "had no effect (FLAGS bits 1-4 still set)")
    return Outcome.passed(f"CONFIG answered in {_ms(cfg[0].t - t):g} ms and SONAR 0 obeyed",
                          latency_ms=_ms(cfg[0].t - t))


@check("robust.unknown-command", "unknown command numbers are ignored", "§3, §9.6", MUST,
       phase=PHASE_MALFORMED)
def unknown_command(b: Bench) -> Outcome:
    junk = (cmds.encode_command(14) + cmds.encode_command(16, 1)
            + cmds.encode_command(34, 0) + cmds.encode_command(27, "x"))
    with b.session() as s:
        t = s.send(junk, "unknown commands 14, 16, 34, 27")
        s.collect(0.3)
        return _still_alive(s, "commands 14, 16, 34 and 27", t0=t)


@check("robust.overlong", "an over-long length byte is survived", "§1.2, §1.4", SHOULD,
       phase=PHASE_MALFORMED)
def overlong(b: Bench) -> Outcome:
    with b.session() as s:
        t = s.send(b"\xfa\xfb\xff\x0b\x3b\x10", "over-long header")
        s.collect(0.15)
        return _still_alive(s, "an FA FB FF header", retry_s=0.15, limit_s=2.0, t0=t)


# ============================================================================ sessions, safety

@check("session.motors-off-after-open", "motors are disabled after OPEN (FLAGS bit 0)",
       "§3, §4.1", MUST, phase=PHASE_RESYNC)
def motors_off_after_open(b: Bench) -> Outcome:
    """The first session enables the motors (no motion commanded) and ends with CLOSE; the
    next one must start with them off (CLOSE disables, OPEN starts disabled)."""
    with b.session() as s:
        if s.state is not None and s.state.estop:
            return Outcome.skipped("the e-stop button is pressed (FLAGS bit 5)")
        s.enable()
    with b.session(fresh=True) as s:   # after the stop path's ENABLE 0 and CLOSE(1)
        sts = s.sips(0.5)
        on = [x for x in sts if x.motors_enabled]
        if not sts:
            return Outcome.failed("no SIP in 0.5 s")
        return Outcome.judge(not on, f"FLAGS 0x{sts[0].flags:04X} in the first SIP"
                             + (f"; motors on in {len(on)} of {len(sts)} SIPs" if on else ""),
                             flags=sts[0].flags)


@check("session.enable-flag", "ENABLE 1 / ENABLE 0 show in FLAGS bit 0", "§3, §5.2", SHOULD)
def enable_flag(b: Bench) -> Outcome:
    cyc = b.sip_cycle_s
    with b.session() as s:
        if s.state is not None and s.state.estop:
            return Outcome.skipped("the e-stop button is pressed (FLAGS bit 5)")
        t1 = s.send(cmds.enable(True), "ENABLE 1")
        on = s.wait_state(lambda x: x.motors_enabled, 5 * cyc)
        t0 = s.send(cmds.enable(False), "ENABLE 0")
        off = s.wait_state(lambda x: not x.motors_enabled, 5 * cyc)
        if on is None or off is None:
            return Outcome.failed("FLAGS bit 0 did not follow " +
                                  ("ENABLE 1" if on is None else "ENABLE 0") + " within 5 cycles")
        c_on, c_off = (on.t_s - t1) / cyc, (off.t_s - t0) / cyc
        ok = c_on <= LATENCY_LIMIT_CYCLES and c_off <= LATENCY_LIMIT_CYCLES
        return Outcome.judge(ok, f"on after {c_on:.1f}, off after {c_off:.1f} SIP cycles",
                             on_cycles=round(c_on, 2), off_cycles=round(c_off, 2))


@check("session.motors-gated", "no motion before ENABLE 1", "§3, §4.1, §9.3", MUST,
       motion="sends VEL 0.10 m/s with the motors disabled; the robot must not move")
def motors_gated(b: Bench) -> Outcome:
    m = _need_motion(b)
    with b.session() as s:
        s.send(cmds.vel(m.v_m_s), "VEL")
        sts = s.sips(1.0)
        top = max((_wheel(x) for x in sts), default=0.0)
        ok = bool(sts) and top < STILL_FRACTION * m.v_m_s
        return Outcome.judge(ok, f"wheels at most {top * 1000:.0f} mm/s in 1 s after VEL "
                                 f"{m.v_m_s * 1000:.0f} mm/s without ENABLE",
                             max_wheel_mm_s=round(top * 1000, 1))


def _drive_until(s: Session, v: float, timeout_s: float = 3.0) -> RobotState | None:
    s.send(cmds.vel(v) + cmds.rvel(0.0), "VEL+RVEL")
    return s.wait_state(lambda x: x.v_m_s >= 0.8 * v, timeout_s)


@check("safety.watchdog-stops", "the watchdog stops the robot when the client goes silent",
       "§4.1", MUST, motion="drives 0.10 m/s, then goes silent until the watchdog stops it "
                            "(about 0.3 m)")
def watchdog_stops(b: Bench) -> Outcome:
    m = _need_motion(b)
    wd = b.watchdog_s
    with b.session(keepalive=False, enable=True) as s:
        if _drive_until(s, m.v_m_s) is None:
            return Outcome.errored(f"the robot never reached {m.v_m_s:.2f} m/s")
        t_last = s.bench.clock.now()
        s.send(cmds.vel(m.v_m_s), "VEL")  # the last client packet
        stop_time = m.v_m_s / b.trans_decel_m_s2
        limit = wd + stop_time + 3 * b.sip_cycle_s + 0.3
        st = s.wait_state(lambda x: _wheel(x) < 0.1 * m.v_m_s, limit + 1.0)
        if st is None:
            v_now = s.state.v_m_s if s.state else math.nan
            return Outcome.failed(f"still at {v_now:.2f} m/s {limit + 1.0:.1f} s after the "
                                  f"last client packet (watchdog {wd:g} s)")
        dt = st.t_s - t_last
        return Outcome.judge(dt <= limit, f"stopped {dt:.2f} s after the last client packet "
                                          f"(watchdog {wd:g} s, limit {limit:.2f} s)",
                             stopped_after_s=round(dt, 3), watchdog_s=wd)


@check("safety.pulse-keepalive", "PULSE alone keeps a moving robot going past the watchdog",
       "§3, §4.1", MUST, motion="drives 0.10 m/s for the watchdog time + 1 s (about 0.35 m)")
def pulse_keepalive(b: Bench) -> Outcome:
    m = _need_motion(b)
    wd = b.watchdog_s
    with b.session(keepalive=False, enable=True) as s:
        if _drive_until(s, m.v_m_s) is None:
            return Outcome.errored(f"the robot never reached {m.v_m_s:.2f} m/s")
        end = s.bench.clock.now() + wd + 1.0
        slow: list[RobotState] = []
        n = 0
        while s.bench.clock.now() < end:
            s.send(cmds.pulse(), "PULSE")
            for x in s.sips(0.5):
                n += 1
                if x.v_m_s < 0.75 * m.v_m_s:
                    slow.append(x)
        ok = not slow and n > 0
        return Outcome.judge(ok, f"{n} SIPs over {wd + 1.0:.1f} s of PULSE only"
                             + (f"; slowed to {min(x.v_m_s for x in slow):.2f} m/s"
                                if slow else f", all at >= 75 % of {m.v_m_s:.2f} m/s"),
                             sips=n, slow_sips=len(slow))


@check("safety.estop", "E_STOP brakes the robot at least as hard as the decel limit", "§3, §9.3",
       MUST, motion="drives 0.10 m/s, then E_STOP")
def estop(b: Bench) -> Outcome:
    m = _need_motion(b)
    cyc = b.sip_cycle_s
    with b.session(enable=True) as s:
        if _drive_until(s, m.v_m_s) is None:
            return Outcome.errored(f"the robot never reached {m.v_m_s:.2f} m/s")
        v0 = s.state.v_m_s if s.state else m.v_m_s
        t = s.send(cmds.estop(), "ESTOP")
        limit = v0 / b.trans_decel_m_s2 + 3 * cyc
        st = s.wait_state(lambda x: _wheel(x) < _rest(m), limit + 1.0)
        if st is None:
            v_now = s.state.v_m_s if s.state else math.nan
            return Outcome.failed(f"still at {v_now:.2f} m/s {limit + 1.0:.1f} s after E_STOP")
        dt = st.t_s - t
        return Outcome.judge(dt <= limit, f"at rest {_ms(dt):g} ms after E_STOP from "
                                          f"{v0:.2f} m/s (limit {_ms(limit):g} ms at the "
                                          f"decel limit)",
                             stop_ms=_ms(dt), decel_m_s2=round(v0 / max(dt, 1e-3), 3))



@check("session.close-stops-sips", "CLOSE stops the SIPs and returns to the sync wait",
       "§3, §4.1", MUST, phase=PHASE_CLOSE)
def close_stops(b: Bench) -> Outcome:
    """Ends the run's session (the client's stop path: ENABLE 0, CLOSE(1)) and watches the
    link: no SIP more than 1.5 cycles after CLOSE, then SYNC0 echoed on the same link. A
    server that closes the link instead (MobileSim/AMRISim on TCP, §9.3, §9.6 5) passes."""
    cyc = b.sip_cycle_s
    seen = b.close_observed(0.5)
    tc = seen.t_close
    if seen.hung_up:
        return Outcome.passed("the robot closed the link on CLOSE(1) (as MobileSim/AMRISim "
                              "on TCP)", hung_up=True)
    late = [rx for rx in seen.after if rx.is_sip and rx.t > tc + 1.5 * cyc]
    if late:
        return Outcome.failed(f"{len(late)} SIPs more than 1.5 cycles after CLOSE(1)",
                              late_sips=len(late))
    last = [rx.t - tc for rx in seen.after if rx.is_sip]
    with b.raw() as link:
        rx, _ = link.sync(0)
        if link.eof:
            return Outcome.passed("SIPs stopped and the robot closed the link on the SYNC0 "
                                  "after CLOSE(1)", hung_up=True)
        if rx is None or rx.type != 0:
            # nothing more will answer on this link: later checks get a new one or skip
            b.reset_link("the server went silent on CLOSE(1) without closing the link "
                         "(session.close-stops-sips)", on_close=True)
            return Outcome.failed("SIPs stopped after CLOSE(1), but SYNC0 was not echoed on "
                                  "the same link within 1 s and the link stayed open "
                                  "(neither back in the sync wait nor hung up)",
                                  hung_up=False)
    return Outcome.passed((f"last SIP {_ms(max(last)):g} ms after CLOSE(1)" if last else
                           "no SIP after CLOSE(1)") + "; SYNC0 echoed on the same link",
                          last_sip_ms=_ms(max(last)) if last else None, hung_up=False)


@check("session.second-after-close", "a second session works after CLOSE", "§4.1, §4.3", MUST,
       phase=PHASE_RESYNC)
def second_after_close(b: Bench) -> Outcome:
    with b.session() as s:
        s.collect(0.3)
    b.end_session()
    t = b.clock.now()
    with b.session() as s:
        dt = b.clock.now() - t
        n = len(_sips(s.collect(0.5)))
    return Outcome.judge(n >= 2, f"re-synced on the same link in {dt:.2f} s, {n} SIPs in 0.5 s",
                         connect_s=round(dt, 3), sips=n)


@check("session.second-after-vanish", "a new client connects after one vanished without CLOSE",
       "§4.4", MUST, phase=PHASE_RESYNC)
def second_after_vanish(b: Bench) -> Outcome:
    """The vanished client is emulated on the held link: OPEN, then silence past the
    watchdog; the next client (ARIA's handshake) must find its way in, through CLOSE."""
    with b.raw() as first:
        if first.handshake() is None:
            return Outcome.errored("SYNC0-SYNC2 did not complete")
        first.send(cmds.open_(1), "OPEN")
        if not _sips(first.collect(1.0, until=lambda rx: rx.is_sip)):
            return Outcome.errored("no SIP after OPEN(1)")
        quiet = first.vanish()
    t = b.clock.now()
    with b.session() as s:
        dt = b.clock.now() - t
        closes = s.client.connection.stats.sent.get("CLOSE", 0)
        n = len(_sips(s.collect(0.5)))
    return Outcome.judge(n >= 2, f"after {quiet:.1f} s of silence, connected in {dt:.2f} s "
                                 f"({closes} CLOSE sent on the way), {n} SIPs in 0.5 s",
                         connect_s=round(dt, 3), closes=closes)


# ============================================================================ commands §3

def _response(b: Bench, t0: float, states: Sequence[RobotState],
              key: Callable[[RobotState], float], target: float, floor: float,
              window_s: float = 0.3) -> tuple[bool, float, float | None, str]:
    """(ok, reached, latency in SIP cycles, text) for a speed command sent at ``t0``."""
    cyc = b.sip_cycle_s
    first = _first(states, lambda x: key(x) * math.copysign(1.0, target) >= 0.1 * abs(target))
    lat = (first.t_s - t0) / cyc if first is not None else None
    reached = _tail_median(states, key, window_s)
    ok = lat is not None and lat <= LATENCY_LIMIT_CYCLES and _speed_ok(reached, target, floor)
    lat_txt = "no response" if lat is None else f"response after {lat:.1f} SIP cycles"
    return ok, reached, lat, lat_txt


def _speed_check(b: Bench, name: str, data: Callable[[MotionLimits], bytes],
                 key: Callable[[RobotState], float], target: Callable[[MotionLimits], float],
                 unit: str, scale: float, floor: float) -> Outcome:
    m = _need_motion(b)
    tgt = target(m)
    with b.session(enable=True) as s:
        t0 = s.send(data(m), name)
        sts = s.sips(1.5)
        ok, reached, lat, txt = _response(b, t0, sts, key, tgt, floor)
    return Outcome.judge(ok, f"{txt}; reached {reached * scale:.1f} {unit} of "
                             f"{tgt * scale:.1f}", latency_cycles=None if lat is None else
                         round(lat, 2), reached=round(reached * scale, 2),
                         commanded=round(tgt * scale, 2))


@check("cmd.vel", "VEL is honoured", "§3 (11)", MUST, motion="drives 0.10 m/s for 1.5 s")
def cmd_vel(b: Bench) -> Outcome:
    return _speed_check(b, "VEL", lambda m: cmds.vel(m.v_m_s), lambda x: x.v_m_s,
                        lambda m: m.v_m_s, "mm/s", 1000.0, 0.005)


@check("cmd.rvel", "RVEL is honoured", "§3 (21)", MUST, motion="turns 15 deg/s for 1.5 s")
def cmd_rvel(b: Bench) -> Outcome:
    return _speed_check(b, "RVEL", lambda m: cmds.rvel(m.w_rad_s), lambda x: x.w_rad_s,
                        lambda m: m.w_rad_s, "deg/s", math.degrees(1.0), math.radians(1.0))


@check("cmd.rotate", "ROTATE is honoured like RVEL", "§3 (9)", SHOULD,
       motion="turns 15 deg/s for 1.5 s")
def cmd_rotate(b: Bench) -> Outcome:
    return _speed_check(b, "ROTATE", lambda m: cmds.rotate(m.w_rad_s), lambda x: x.w_rad_s,
                        lambda m: m.w_rad_s, "deg/s", math.degrees(1.0), math.radians(1.0))


@check("cmd.vel2", "VEL2 drives the wheels independently (high byte = left)", "§3 (32), §2",
       SHOULD, motion="left wheel 0.06 m/s, right 0.10 m/s for 1.5 s")
def cmd_vel2(b: Bench) -> Outcome:
    m = _need_motion(b)
    div = b.params.vel2_divisor if b.params else 20.0
    right = m.v_m_s
    left = 0.6 * m.v_m_s
    with b.session(enable=True) as s:
        t0 = s.send(cmds.vel2(left, right, div), "VEL2")
        sts = s.sips(1.5)
    q = div / 1000.0
    lw, rw = round(left / q) * q, round(right / q) * q  # what the wire can say
    ok_l, got_l, _, _ = _response(b, t0, sts, lambda x: x.left_m_s, lw, 0.005)
    ok_r, got_r, lat_r, txt = _response(b, t0, sts, lambda x: x.right_m_s, rw, 0.005)
    return Outcome.judge(ok_l and ok_r, f"{txt}; left {got_l * 1000:.0f} of {lw * 1000:.0f}, "
                                        f"right {got_r * 1000:.0f} of {rw * 1000:.0f} mm/s",
                         left_mm_s=round(got_l * 1000, 1), right_mm_s=round(got_r * 1000, 1),
                         latency_cycles=None if lat_r is None else round(lat_r, 2))


def _heading_check(b: Bench, name: str, relative: bool) -> Outcome:
    m = _need_motion(b)
    cyc = b.sip_cycle_s
    with b.session(enable=True) as s:
        st0 = s.state or s.wait_state(lambda x: True, 1.0)
        if st0 is None:
            return Outcome.errored("no SIP")
        th0 = _th_raw(st0, b)
        target = wrap_angle(th0 + m.turn_rad)
        deg = round(math.degrees(target if not relative else m.turn_rad))
        target = wrap_angle(math.radians(deg) if not relative else th0 + math.radians(deg))
        data = cmds.encode_command(Command.DHEAD if relative else Command.HEAD, deg)
        t0 = s.send(data, name)
        got = s.collect(6.0, until=lambda rx: rx.state is not None
                        and abs(wrap_angle(_th_raw(rx.state, b) - target)) < HEADING_TOL_RAD
                        and abs(rx.state.w_rad_s) < math.radians(0.5))
        sts = _states(got)
        first = _first(sts, lambda x: x.w_rad_s > math.radians(1.0))
        lat = (first.t_s - t0) / cyc if first else None
        end = sts[-1] if sts else st0
        err = wrap_angle(_th_raw(end, b) - target)
    ok = abs(err) <= HEADING_TOL_RAD and lat is not None and lat <= LATENCY_LIMIT_CYCLES
    what = f"DHEAD {deg:+d} deg" if relative else \
        f"HEAD {deg} deg (a {math.degrees(m.turn_rad):.0f} deg turn)"
    return Outcome.judge(ok, f"{what}: " +
                         ("no response" if lat is None else f"response after {lat:.1f} cycles")
                         + f", final error {math.degrees(err):+.2f} deg after "
                           f"{end.t_s - t0:.2f} s",
                         error_deg=round(math.degrees(err), 3),
                         latency_cycles=None if lat is None else round(lat, 2),
                         settle_s=round(end.t_s - t0, 3))


@check("cmd.head", "HEAD turns to an absolute heading in the THPOS frame", "§3 (12), §5.3",
       MUST, motion="turns 15 deg in place")
def cmd_head(b: Bench) -> Outcome:
    return _heading_check(b, "HEAD", relative=False)


@check("cmd.dhead", "DHEAD turns by a relative angle", "§3 (13)", SHOULD,
       motion="turns 15 deg in place")
def cmd_dhead(b: Bench) -> Outcome:
    return _heading_check(b, "DHEAD", relative=True)


@check("cmd.move", "MOVE translates by a distance and stops", "§3 (8)", MUST,
       motion="moves 0.10 m forward")
def cmd_move(b: Bench) -> Outcome:
    m = _need_motion(b)
    cyc = b.sip_cycle_s
    with b.session(enable=True) as s:
        st0 = s.state or s.wait_state(lambda x: True, 1.0)
        if st0 is None:
            return Outcome.errored("no SIP")
        t0 = s.send(cmds.move(m.move_m), "MOVE")

        def dist(x: RobotState) -> float:
            return math.hypot(x.x_m - st0.x_m, x.y_m - st0.y_m)
        got = s.collect(6.0, until=lambda rx: rx.state is not None and
                        dist(rx.state) > 0.5 * m.move_m and _wheel(rx.state) < _rest(m))
        sts = _states(got) + s.sips(3 * cyc)   # and it stays there
        first = _first(sts, lambda x: x.v_m_s > 0.005)
        rest = _first([x for x in sts if dist(x) > 0.5 * m.move_m],
                      lambda x: _wheel(x) < _rest(m))
    lat = (first.t_s - t0) / cyc if first else None
    d = dist(sts[-1]) if sts else 0.0
    ok = abs(d - m.move_m) <= MOVE_TOL_M and rest is not None and lat is not None \
        and lat <= LATENCY_LIMIT_CYCLES
    return Outcome.judge(ok, f"moved {d * 1000:.1f} mm of {m.move_m * 1000:.0f}, " +
                         ("no response" if lat is None else f"response after {lat:.1f} cycles")
                         + ("" if rest else ", never came to rest"),
                         moved_mm=round(d * 1000, 2), latency_cycles=None if lat is None
                         else round(lat, 2),
                         settle_s=None if rest is None else round(rest.t_s - t0, 3))


@check("cmd.stop", "STOP brings the robot to rest", "§3 (29)", SHOULD,
       motion="drives 0.10 m/s, then STOP")
def cmd_stop(b: Bench) -> Outcome:
    m = _need_motion(b)
    cyc = b.sip_cycle_s
    with b.session(enable=True) as s:
        if _drive_until(s, m.v_m_s) is None:
            return Outcome.errored(f"the robot never reached {m.v_m_s:.2f} m/s")
        t = s.send(cmds.stop(), "STOP")
        limit = m.v_m_s / b.trans_decel_m_s2 * 1.3 + 3 * cyc
        st = s.wait_state(lambda x: _wheel(x) < _rest(m), limit + 1.0)
    if st is None:
        return Outcome.failed(f"not at rest {limit + 1.0:.1f} s after STOP")
    dt = st.t_s - t
    return Outcome.judge(dt <= limit, f"at rest {_ms(dt):g} ms after STOP (limit "
                                      f"{_ms(limit):g} ms)", stop_ms=_ms(dt))


def _restore_limits(s: Session, b: Bench) -> None:
    """Put back the session limits CONFIG reported (a real robot may keep what we set)."""
    cfg = b.config
    if cfg is None:
        return
    out = b""
    if cfg.trans_vel_max:
        out += cmds.encode_command(Command.SETV, cfg.trans_vel_max)
    if cfg.trans_accel:
        out += cmds.encode_command(Command.SETA, cfg.trans_accel)
    if cfg.trans_decel:
        out += cmds.encode_command(Command.SETA, -cfg.trans_decel)
    if cfg.rot_accel:
        out += cmds.encode_command(Command.SETRA, cfg.rot_accel)
    if cfg.rot_decel:
        out += cmds.encode_command(Command.SETRA, -cfg.rot_decel)
    if out:
        s.send(out, "restore limits")


@check("cmd.setv", "SETV caps the translational speed", "§3 (6)", MUST,
       motion="drives at a 0.05 m/s cap (VEL 0.10 m/s) for 1.5 s")
def cmd_setv(b: Bench) -> Outcome:
    m = _need_motion(b)
    cap = 0.5 * m.v_m_s
    with b.session(enable=True) as s:
        try:
            s.send(cmds.setv(cap), "SETV")
            s.collect(b.sip_cycle_s)
            s.send(cmds.vel(m.v_m_s), "VEL")
            sts = s.sips(1.5)
            s.send(cmds.vel(0.0), "VEL")
            s.wait_state(lambda x: _wheel(x) < _rest(m), 2.0)
        finally:
            _restore_limits(s, b)
    reached = _tail_median(sts, lambda x: x.v_m_s, 0.3)
    ok = reached <= cap * (1 + SPEED_TOL) + 0.003 and reached >= cap * (1 - SPEED_TOL) - 0.003
    return Outcome.judge(ok, f"reached {reached * 1000:.0f} mm/s under SETV "
                             f"{cap * 1000:.0f} (VEL {m.v_m_s * 1000:.0f})",
                         reached_mm_s=round(reached * 1000, 1), cap_mm_s=round(cap * 1000, 1))


def _slope(states: Sequence[RobotState], key: Callable[[RobotState], float],
           lo: float, hi: float) -> float | None:
    """Mean rate of change of ``key`` between its first crossings of ``lo`` and ``hi``."""
    a = _first(states, lambda x: abs(key(x)) >= lo)
    c = _first(states, lambda x: abs(key(x)) >= hi)
    if a is None or c is None or c.t_s <= a.t_s:
        return None
    return (abs(key(c)) - abs(key(a))) / (c.t_s - a.t_s)


def _decel_slope(states: Sequence[RobotState], key: Callable[[RobotState], float],
                 hi: float, lo: float) -> float | None:
    a = _first(states, lambda x: abs(key(x)) <= hi)
    c = _first(states, lambda x: abs(key(x)) <= lo)
    if a is None or c is None or c.t_s <= a.t_s:
        return None
    return (abs(key(a)) - abs(key(c))) / (c.t_s - a.t_s)


def _accel_check(b: Bench, rot: bool) -> Outcome:
    m = _need_motion(b)
    if rot:
        target, acc = m.w_rad_s, math.radians(30.0)
        setc, unit, scale = Command.SETRA, "deg/s2", math.degrees(1.0)
        go, halt = cmds.rvel(target), cmds.rvel(0.0)

        def key(x: RobotState) -> float:
            return x.w_rad_s
        wire = round(math.degrees(acc))
    else:
        target, acc = m.v_m_s, 0.1
        setc, unit, scale = Command.SETA, "mm/s2", 1000.0
        go, halt = cmds.vel(target), cmds.vel(0.0)

        def key(x: RobotState) -> float:
            return x.v_m_s
        wire = round(acc * 1000)
    with b.session(enable=True) as s:
        try:
            s.send(cmds.encode_command(setc, wire) + cmds.encode_command(setc, -wire),
                   setc.name)
            s.collect(b.sip_cycle_s)
            s.send(go, "go")
            up = s.sips(target / acc + 1.0)
            s.send(halt, "halt")
            down = s.sips(target / acc + 1.0)
        finally:
            _restore_limits(s, b)
    a_up = _slope(up, key, 0.2 * target, 0.8 * target)
    a_dn = _decel_slope(down, key, 0.8 * target, 0.2 * target)
    if a_up is None or a_dn is None:
        return Outcome.failed(f"{'accel' if a_up is None else 'decel'} ramp not seen "
                              f"(never crossed 20 %..80 % of the speed)")
    ok = abs(a_up - acc) <= ACCEL_TOL * acc and abs(a_dn - acc) <= ACCEL_TOL * acc
    return Outcome.judge(ok, f"accel {a_up * scale:.0f}, decel {a_dn * scale:.0f} {unit} "
                             f"(set ±{acc * scale:.0f})", accel=round(a_up * scale, 1),
                         decel=round(a_dn * scale, 1), set=round(acc * scale, 1))


@check("cmd.seta", "SETA sets the acceleration (+) and deceleration (−)", "§3 (5)", MUST,
       motion="drives to 0.10 m/s and back at 0.1 m/s2")
def cmd_seta(b: Bench) -> Outcome:
    return _accel_check(b, rot=False)


@check("cmd.setra", "SETRA sets the rotational acceleration (+) and deceleration (−)",
       "§3 (23)", MUST, motion="turns to 15 deg/s and back at 30 deg/s2")
def cmd_setra(b: Bench) -> Outcome:
    return _accel_check(b, rot=True)


# ============================================================================ optional §6

def _stream_packets(b: Bench, on: bytes, off: bytes, ptype: int, what: str,
                    judge: Callable[[Rx], str | None]) -> Outcome:
    cyc = b.sip_cycle_s
    with b.session() as s:
        t = s.send(on, f"{what} on")
        got = s.collect(1.0)
        pk = [rx for rx in got if rx.type == ptype]
        if not pk:
            s.send(off, f"{what} off")
            return Outcome.skipped(f"not provided: no 0x{ptype:02X} packet within 1 s of "
                                   f"{what} 2")
        n_sips = len([rx for rx in got if rx.is_sip and rx.t >= pk[0].t])
        bad = next((p for p in (judge(rx) for rx in pk) if p), None)
        t_off = s.send(off, f"{what} off")
        after = s.collect(1.0)
        late = [rx for rx in after if rx.type == ptype and rx.t > t_off + 1.5 * cyc]
    lat = (pk[0].t - t) / cyc
    if bad:
        return Outcome.failed(f"{len(pk)} packets; {bad}")
    ok = not late and len(pk) >= max(1, n_sips - 1)
    return Outcome.judge(ok, f"{len(pk)} packets for {n_sips} SIPs, first after {lat:.1f} "
                             f"cycles" + (f"; {len(late)} more after {what} 0" if late else
                                          f"; stopped by {what} 0"),
                         packets=len(pk), sips=n_sips, late=len(late))


@check("opt.encoder", "ENCODER 2 streams 0x90 packets, ENCODER 0 stops them", "§6.2", MAY)
def opt_encoder(b: Bench) -> Outcome:
    def judge(rx: Rx) -> str | None:
        n = len(rx.packet.payload)
        return None if n >= 8 else f"a {n}-byte payload (expected 2 × i32)"
    return _stream_packets(b, cmds.encoder(2), cmds.encoder(0), PacketType.ENCODER, "ENCODER",
                           judge)


@check("opt.io", "IOREQUEST 2 streams 0xF0 IO packets, IOREQUEST 0 stops them", "§6.3", MAY)
def opt_io(b: Bench) -> Outcome:
    def judge(rx: Rx) -> str | None:
        p = rx.packet.payload
        i = 0
        for width, name in ((1, "digital in"), (1, "digital out"), (2, "analog")):
            if i >= len(p):
                return f"ends before the {name} count"
            n = p[i]
            i += 1 + width * n
        return None if i == len(p) else f"{len(p)} bytes for counts that need {i}"
    return _stream_packets(b, cmds.iorequest(2), cmds.iorequest(0), 0xF0, "IOREQUEST", judge)


@check("opt.sonar-toggle", "SONAR 0 / SONAR 1 stop and restart the sonar", "§3 (28), §5.2",
       SHOULD)
def sonar_toggle(b: Bench) -> Outcome:
    cyc = b.sip_cycle_s
    with b.session() as s:
        before = s.sips(3 * cyc)
        if not any(x.sip is not None and x.sip.sonar for x in before):
            return Outcome.skipped("no sonar readings in the SIPs (no sonar fitted?)")
        t0 = s.send(cmds.sonar(False), "SONAR 0")
        off = s.wait_state(lambda x: not x.sonar_enabled and x.sip is not None
                           and not x.sip.sonar, 5 * cyc)
        quiet = s.sips(3 * cyc)
        t1 = s.send(cmds.sonar(True), "SONAR 1")
        on = s.wait_state(lambda x: x.sonar_enabled and x.sip is not None
                          and bool(x.sip.sonar), 5 * cyc)
    leaks = [x for x in quiet if x.sip is not None and (x.sip.sonar or x.sonar_enabled)]
    if off is None or leaks:
        return Outcome.failed("SONAR 0 did not clear FLAGS bits 1-4 and the readings "
                              "within 5 cycles" if off is None else
                              f"{len(leaks)} SIPs with sonar after SONAR 0")
    if on is None:
        return Outcome.failed("SONAR 1 did not bring the readings back within 5 cycles")
    return Outcome.passed(f"off after {(off.t_s - t0) / cyc:.1f}, back after "
                          f"{(on.t_s - t1) / cyc:.1f} SIP cycles",
                          off_cycles=round((off.t_s - t0) / cyc, 2),
                          on_cycles=round((on.t_s - t1) / cyc, 2))


@check("opt.sonar-count", "every sonar of the parameter file is reported", "§5.4, §7", MAY)
def sonar_count(b: Bench) -> Outcome:
    sips = [rx.sip for rx in _stream(b) if rx.sip is not None]
    seen = {n for s in sips for n, _ in s.sonar}
    if not seen:
        return Outcome.skipped("no sonar readings in the SIPs")
    want = set(b.params.sonar_numbers) if b.params else set()
    missing = sorted(want - seen)
    per = max(len(s.sonar) for s in sips)
    return Outcome.judge(not missing, f"{len(seen)} transducers seen in 3 s (up to {per} per "
                                      f"SIP), param file lists {len(want)}"
                         + (f"; never seen: {missing[:8]}" if missing else ""),
                         seen=len(seen), expected=len(want), per_sip=per)


@check("opt.battery", "battery fields are plausible and agree", "§5.2", MAY)
def battery(b: Bench) -> Outcome:
    sips = [rx.sip for rx in _stream(b) if rx.sip is not None]
    if not sips:
        return Outcome.failed("no SIP in 3 s")
    s = sips[-1]
    v = s.battery_dv / 10.0
    x10 = s.battery_x10
    problems = []
    if not 5.0 <= v <= 25.5 and not (x10 and s.battery_dv == 255):
        problems.append(f"BATTERY {v:.1f} V outside 5..25.5 V")
    if x10 is not None and x10 and s.battery_dv != 255 and abs(x10 / 10.0 - v) > 0.2:
        problems.append(f"BATTERYX10 {x10 / 10:.1f} V != BATTERY {v:.1f} V")
    txt = f"BATTERY {v:.1f} V" + (f", BATTERYX10 {x10 / 10:.1f} V" if x10 is not None else "")
    if s.state_of_charge is not None:
        txt += f", charge {s.state_of_charge} %"
    return Outcome.judge(not problems, "; ".join(problems) or txt, battery_v=v,
                         battery_x10_v=None if x10 is None else x10 / 10.0)

