"""Lockstep runner: the simulated robot and a client in one process, on one virtual clock.

Owns :class:`VirtualClock` (``now()``, ``sleep(dt)``, ``sleep_until(t)``) and
:class:`LockstepRobot`, which joins a :class:`sim.plant.Plant` and a
:class:`sim.firmware.Firmware` to the clock. Advancing the clock (by ``sleep``/``sleep_until``
or by a transport ``read`` that waits) steps the plant and collects the bytes the firmware
emits, each stamped with the virtual time it was sent. :meth:`LockstepRobot.transport`
returns the client end of the link; it satisfies ``arcos.transport.Transport`` (``write``,
``read(timeout_s)``, ``set_baud``, ``close``), so the project's real ``ArcosClient`` runs
unchanged and every byte crosses both codecs, with no socket, no thread and no sleep.

Determinism: everything is a function of the inputs and ``seed`` (plant noise, fault RNG).
A 60 s run costs what 60 s of plant integration costs (see ``benchmarks/bench_lockstep.py``).

Design for later users (closed-loop tests, ``powerbot run --lockstep``, tuning sweeps):
``truth()`` snapshots ground truth, ``on_truth`` receives it every firmware tick (the truth
log), ``faults`` accepts a :class:`sim.faults.FaultInjector` or spec strings, and a hangup
fault makes the current transport raise ``arcos.errors.LinkLost`` (a new ``transport()``
reconnects, as a client reopening the pty would).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

import structlog

from powerbot.arcos.errors import LinkLost

from ._wire import Conversions
from .faults import FaultInjector, FaultSpec
from .firmware import Firmware, FirmwareConfig, load_firmware_params
from .laser import SimLaser
from .truthlog import truth_snapshot
from .world import World

if TYPE_CHECKING:
    from powerbot.arcos.params import RobotParams
    from powerbot.model.robot import PhysicalParams

    from .plant import Plant

__all__ = ["LockstepRobot", "LockstepTransport", "VirtualClock", "make_plant", "variant_faults"]

log = structlog.get_logger(__name__)


class VirtualClock:
    """A clock that only moves when told to; listeners are stepped as it moves.

    ``now()`` is monotonic seconds. ``sleep(dt)``/``sleep_until(t)`` advance it and call every
    listener with the new time (a :class:`LockstepRobot` subscribes itself).
    """

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._listeners: list[Callable[[float], None]] = []
        self._busy = False

    def now(self) -> float:
        return self._t

    monotonic = now

    def subscribe(self, fn: Callable[[float], None]) -> None:
        self._listeners.append(fn)

    def unsubscribe(self, fn: Callable[[float], None]) -> None:
        if fn in self._listeners:
            self._listeners.remove(fn)

    def advance_to(self, t: float) -> None:
        """Move to ``t`` (never backwards) and step the listeners."""
        if t <= self._t:
            return
        if self._busy:
            raise RuntimeError("VirtualClock advanced from inside a listener "
                               f"(at {self._t:.6f} s, asked for {t:.6f} s)")
        self._busy = True
        try:
            for fn in list(self._listeners):
                fn(t)
            self._t = t
        finally:
            self._busy = False

    def sleep_until(self, t: float) -> None:
        self.advance_to(t)

    def sleep(self, dt: float) -> None:
        if dt > 0:
            self.advance_to(self._t + dt)


def make_plant(physics: str | PhysicalParams = "default", *,
               initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0), seed: int = 0,
               dist_conv_mm: float | None = None, variants: Iterable[str] = (),
               sip_cycle_s: float = 0.1,
               **plant_config: object) -> Plant:
    """Build a ``sim.plant.Plant``.

    Args:
        physics: an ``etc/sim`` name or YAML path (``sim.plant.load_sim_config``), a
            ``sim.model`` preset name (``default``, ``seed-literal``), or ``PhysicalParams``.
        initial_pose: true axle pose (m, m, rad) at start; odometry starts there too.
        seed: plant noise seed.
        dist_conv_mm: encoder quantum (the robot parameter the firmware reports with).
        variants: robot-variant specs (``sim.variants``), applied after ``plant_config``;
            their link part (``sip-jitter``) is not a plant's: see :func:`variant_faults`.
        sip_cycle_s: the firmware's SIP cycle (the ``latency`` variant counts in it).
        **plant_config: overrides of ``sim.plant.PlantConfig`` fields.
    """
    import dataclasses
    import pathlib

    from powerbot.model import robot as model

    from .plant import Plant, PlantConfig, PlantError, load_sim_config, sim_config_names

    if isinstance(physics, str):
        path = pathlib.Path(physics)
        names = sim_config_names()
        if path.suffix in (".yaml", ".yml") or physics in names:
            sc = load_sim_config(physics)
            params, pcfg = sc.physical, sc.plant
        elif physics in model.PRESETS:
            params, pcfg = model.preset(physics), PlantConfig()
        else:
            raise PlantError("physics", "name", "a preset (" + ", ".join(
                sorted(set(names) | set(model.PRESETS))) + ") or FILE.yaml", physics)
    else:
        params, pcfg = physics, PlantConfig()
    over: dict[str, Any] = dict(plant_config)   # Any: PlantConfig's fields, of their own types
    over["seed"] = seed
    if dist_conv_mm is not None:
        over["dist_conv_mm"] = dist_conv_mm
    pcfg = dataclasses.replace(pcfg, **over)
    specs = tuple(variants)
    if specs:
        from .variants import apply_variants

        build = apply_variants(specs, params, pcfg, sip_cycle_s=sip_cycle_s)
        params, pcfg = build.physical, build.plant
    return Plant(params, pcfg, initial_pose=initial_pose)


def variant_faults(variants: Iterable[str]) -> list[str]:
    """The link faults (``sim.faults`` specs) the robot variants ask for (``sip-jitter``)."""
    from powerbot.model.robot import PhysicalParams

    from .plant import PlantConfig
    from .variants import apply_variants

    specs = tuple(variants)
    if not specs:
        return []
    return list(apply_variants(specs, PhysicalParams(), PlantConfig()).faults)


class LockstepTransport:
    """Client end of the lockstep link (``arcos.transport.Transport``).

    ``read(timeout_s)`` advances the shared virtual clock until robot bytes are due or the
    timeout passes; ``write`` hands bytes to the firmware at the current virtual time.
    """

    def __init__(self, robot: LockstepRobot) -> None:
        self._robot = robot
        self._rx: list[tuple[float, int, bytes]] = []   # heap of (due, seq, bytes)
        self._seq = 0
        self.closed = False
        self.lost = False
        self.url = "lockstep://"
        self.is_serial = False  # an in-memory link: no baud, no WMS2, no HOSTBAUD
        self.baud = 9600
        self.bytes_in = 0
        self.bytes_out = 0

    # robot side
    def _deliver(self, due: float, data: bytes) -> None:
        heapq.heappush(self._rx, (due, self._seq, data))
        self._seq += 1

    def _hangup(self) -> None:
        self.lost = True
        self._rx.clear()

    def _check(self) -> None:
        if self.lost:
            raise LinkLost("lockstep link hung up (fault)", expected="an open link",
                           found="hangup")
        if self.closed:
            raise LinkLost("lockstep transport is closed", expected="an open transport",
                           found="closed")

    def _take_due(self, now: float) -> bytes:
        out = []
        while self._rx and self._rx[0][0] <= now + 1e-12:
            out.append(heapq.heappop(self._rx)[2])
        data = b"".join(out)
        self.bytes_in += len(data)
        return data

    # client side (Transport protocol)
    def write(self, data: bytes) -> None:
        self._check()
        self.bytes_out += len(data)
        self._robot._from_client(bytes(data))

    def read(self, timeout_s: float) -> bytes:
        self._check()
        clock = self._robot.clock
        deadline = clock.now() + max(0.0, timeout_s)
        while True:
            self._robot.advance(clock.now())
            self._check()
            data = self._take_due(clock.now())
            if data:
                return data
            nxt = min(self._robot.next_due(), self._rx[0][0] if self._rx else math.inf)
            if nxt > deadline:
                clock.advance_to(deadline)
                self._check()
                return self._take_due(clock.now())
            clock.advance_to(max(nxt, clock.now()))

    def set_baud(self, baud: int) -> None:
        self._check()
        self.baud = int(baud)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._robot._client_closed(self)

    def __enter__(self) -> LockstepTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LockstepRobot:
    """A simulated robot (plant + firmware) driven by a :class:`VirtualClock`.

    Args:
        clock: the shared virtual clock (the robot subscribes to it).
        plant: a ``sim.plant.Plant``; built with :func:`make_plant` from ``physics``,
            ``initial_pose`` and ``seed`` when omitted.
        firmware: a ready :class:`Firmware` over ``plant``; built from ``config`` when omitted.
        config: :class:`FirmwareConfig` for the built firmware.
        world: walls for the sonar.
        faults: a :class:`FaultInjector` or fault specs (strings / :class:`FaultSpec`).
        on_truth: called with ``truth()`` after every firmware tick (``sim.truthlog``).
        seed: seeds the plant noise and the fault RNG.
        latency_s: one-way link delay robot->client (s); 0 = ideal link.
        laser: a ``sim.laser.SimLaser`` for the built firmware (None = no laser).
        variants: robot-variant specs (``sim.variants``; docs/sim.md "Robot variants") for
            the built plant, their link faults added to ``faults``.
    """

    def __init__(self, clock: VirtualClock, plant: Plant | None = None,
                 firmware: Firmware | None = None, *, config: FirmwareConfig | None = None,
                 physics: str | PhysicalParams = "default",
                 initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 world: World | None = None,
                 faults: FaultInjector | Iterable[FaultSpec | str] | None = None,
                 on_truth: Callable[[dict[str, object]], None] | None = None,
                 params: RobotParams | None = None, seed: int = 0, latency_s: float = 0.0,
                 plant_options: Mapping[str, object] | None = None,
                 laser: SimLaser | None = None, variants: Iterable[str] = ()) -> None:
        self.clock = clock
        self.variants = tuple(variants)
        if firmware is None:
            config = config or FirmwareConfig()
            if params is None:
                params = load_firmware_params(config.subclass)
            if plant is None:
                plant = make_plant(physics, initial_pose=initial_pose, seed=seed,
                                   dist_conv_mm=Conversions.from_params(params).dist_conv_mm,
                                   variants=self.variants, sip_cycle_s=config.sip_cycle_s,
                                   **(plant_options or {}))
            firmware = Firmware(plant, config, params=params, world=world, start=clock.now(),
                                laser=laser)
        self.firmware = firmware
        from .plant import Plant as _Plant  # loaded already: the firmware's plant is one

        driven = firmware.plant.plant
        if not isinstance(driven, _Plant):   # the robot's users reach Plant's own methods
            raise TypeError(f"LockstepRobot needs a firmware over a sim.plant.Plant, "
                            f"not {type(driven).__name__}")
        self.plant: Plant = driven
        link_faults = variant_faults(self.variants)
        if isinstance(faults, FaultInjector):
            self.faults = faults
            for spec in link_faults:
                faults.add(spec)
        else:
            self.faults = FaultInjector([*list(faults or ()), *link_faults], seed=seed,
                                        t0=clock.now())
        self.on_truth = on_truth
        if on_truth is not None:
            firmware.on_tick = lambda t, fw: on_truth(self.truth())
        self.latency_s = latency_s
        self._link: LockstepTransport | None = None
        clock.subscribe(self.advance)

    # ---------------------------------------------------------------- client link
    def transport(self) -> LockstepTransport:
        """A new client end; an earlier one is dropped (the client 'reopened the port')."""
        if self._link is not None and not self._link.closed:
            self._link.closed = True
            self.firmware.connection_lost()
        self._link = LockstepTransport(self)
        return self._link

    def _client_closed(self, link: LockstepTransport) -> None:
        if link is self._link:
            self.firmware.connection_lost()
            self._link = None

    def _from_client(self, data: bytes) -> None:
        now = self.clock.now()
        self.advance(now)
        data = self.faults.incoming(data, now)
        if data:
            self.firmware.receive(data, now)
        self._collect(now)

    # ---------------------------------------------------------------- time
    def next_due(self) -> float:
        return min(self.firmware.next_due(), self.faults.next_event_time())

    def _collect(self, t: float) -> None:
        packets = self.firmware.poll_packets(t)
        if self.faults.take_hangup():
            log.warning("hangup", t_s=round(t, 4))
            if self._link is not None:
                self._link._hangup()
                self.firmware.connection_lost()
                self._link = None
        if not packets:
            return
        link = self._link
        if link is None or link.closed:
            return  # nobody listening: bytes go nowhere (as on an unopened pty)
        for due, data in self.faults.outgoing(packets, t):
            link._deliver(due + self.latency_s, data)

    def advance(self, t: float) -> None:
        """Step faults, firmware and plant to ``t``, stamping each packet with its time."""
        while True:
            nd = self.next_due()
            if nd > t:
                break
            nd = max(nd, self.firmware.now)
            self.faults.update(nd, self.firmware)
            self._collect(nd)
            if self.next_due() <= nd:   # nothing progressed: step one firmware tick
                self.firmware.advance(nd + self.firmware.config.tick_s)
        self.faults.update(t, self.firmware)
        self.firmware.advance(t)
        self._collect(t)

    def run_for(self, duration_s: float) -> None:
        """Advance the shared clock by ``duration_s`` (robot only, no client reads)."""
        self.clock.sleep(duration_s)

    # ---------------------------------------------------------------- truth
    def truth(self) -> dict[str, object]:
        """Ground truth at the firmware's current time: plant truth + firmware state."""
        return truth_snapshot(self.firmware)
