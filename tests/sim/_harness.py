"""Sans-IO test harness: a Firmware driven directly, on a manual time base, decoded replies."""

from __future__ import annotations

from powerbot.arcos import commands as C
from powerbot.arcos.codec import Decoder
from powerbot.arcos.packets import Identity, Sip, SyncReply, decode_packet
from powerbot.sim.firmware import Firmware, FirmwareConfig
from powerbot.sim.lockstep import make_plant


class Harness:
    def __init__(self, config: FirmwareConfig | None = None, plant=None, **fw_kw) -> None:
        # long watchdog by default: tests that are not about it need not send PULSEs
        config = config or FirmwareConfig(watchdog_s=1e6)
        self.fw = Firmware(plant if plant is not None else make_plant(), config, **fw_kw)
        self.dec = Decoder()
        self.t = 0.0
        self.log: list[tuple[float, object]] = []

    def send(self, data: bytes) -> list:
        """Send at the current time; return the replies due right away."""
        self.fw.receive(data, self.t)
        return self._take()

    def _take(self) -> list:
        out = [decode_packet(p) for p in self.dec.feed(self.fw.poll(self.t))]
        self.log.extend((self.t, p) for p in out)
        return out

    def run(self, dt: float, step: float = 0.01) -> list:
        """Advance ``dt`` seconds collecting everything emitted, in ``step`` increments."""
        out = []
        end = self.t + dt
        while self.t < end - 1e-9:
            self.t = min(end, self.t + step)
            out += self._take()
        return out

    def sips(self, dt: float, step: float = 0.01) -> list[Sip]:
        return [p for p in self.run(dt, step) if isinstance(p, Sip)]

    def handshake(self) -> None:
        assert self.send(C.sync0()) == [SyncReply(0)]
        assert self.send(C.sync1()) == [SyncReply(1)]
        ident = self.send(C.sync2())
        assert len(ident) == 1 and isinstance(ident[0], Identity)

    def open(self, enable: bool = True) -> None:
        self.handshake()
        self.send(C.open_(1))
        if enable:
            self.send(C.enable(True))
