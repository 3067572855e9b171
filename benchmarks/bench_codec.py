"""Codec throughput: decoder packets/s on full PowerBot SIP streams (32 sonar readings + tail =
137 bytes/packet, spec §5.4), clean and with ~10 % garbage bytes, fed in realistic chunks; and
encoder throughput (commands/s, SIPs/s). Printed beside the serial wire limit.

Run: ``.venv/bin/python -m benchmarks codec``.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable

from powerbot.arcos import commands
from powerbot.arcos.codec import Decoder
from powerbot.arcos.packets import Sip, encode_sip

N_PACKETS = 20000
WIRE_BAUD = 115200


def _sip(k: int) -> Sip:
    return Sip(
        type=0x33, xpos=(k * 7) & 0x7FFF, ypos=(k * 3) & 0x7FFF, th_counts=(k % 4096) - 2048,
        left_vel=300, right_vel=320, battery_dv=128, stall_bumpers=0, control=0, flags=0x1F,
        compass=0, sonar=tuple((i, 500 + (i * 37 + k) % 4500) for i in range(32)), grip_state=0,
        anport=0, analog=0, digin=0xFF, digout=0xFF, battery_x10=128, charge_state=0,
        rotvel_ddeg_s=15, fault_flags=0, latvel=0, temperature=-127, state_of_charge=100,
    )


def _stream(garbage: float, rng: random.Random) -> bytes:
    out = bytearray()
    for k in range(N_PACKETS):
        pkt = encode_sip(_sip(k))
        if garbage:
            # ~`garbage` of all bytes are noise, in bursts between packets
            n = int(rng.expovariate(1.0 / (len(pkt) * garbage / (1 - garbage))))
            out += bytes(rng.randrange(256) for _ in range(n))
        out += pkt
    return bytes(out)


def _chunks(data: bytes, rng: random.Random) -> list[bytes]:
    # what a serial/pty read() returns: anything from a few bytes to a few hundred
    out = []
    i = 0
    while i < len(data):
        n = rng.choice((8, 32, 64, 137, 256, 512))
        out.append(data[i : i + n])
        i += n
    return out


def _decode_rate(chunks: list[bytes], timer: Callable[[], float] = time.perf_counter
                 ) -> tuple[float, int, dict[str, int]]:
    d = Decoder()
    t0 = timer()
    n = 0
    for i, c in enumerate(chunks):
        n += len(d.feed(c, now=i * 1e-3))
    dt = timer() - t0
    return n / dt, n, d.rejected


def main() -> None:
    rng = random.Random(1)
    sip_len = len(encode_sip(_sip(0)))
    wire_sips = WIRE_BAUD / 10 / sip_len
    print(f"sip_bytes: {sip_len} bytes")
    print(f"wire_limit_115200_baud: {wire_sips:.0f} SIPs/s")

    clean = _stream(0.0, rng)
    chunks = _chunks(clean, rng)
    rate, n, rej = _decode_rate(chunks)
    assert n == N_PACKETS, (n, rej)
    print(f"decode_clean: {rate:.0f} packets/s ({rate / wire_sips:.0f}x wire limit)")
    cpu = max(_decode_rate(chunks, time.process_time)[0] for _ in range(3))
    print(f"decode_clean_cpu: {cpu:.0f} packets/s (per CPU second, best of 3; goal 250000)")

    noisy = _stream(0.10, rng)
    frac = 1 - len(clean) / len(noisy)
    rate, n, rej = _decode_rate(_chunks(noisy, rng))
    print(f"decode_garbage_{frac * 100:.0f}pct: {rate:.0f} packets/s "
          f"(recovered {n}/{N_PACKETS}, rejected {sum(rej.values())})")

    one_byte = [clean[i : i + 1] for i in range(137 * 2000)]
    rate, n, _ = _decode_rate(one_byte)
    print(f"decode_one_byte_per_feed: {rate:.0f} packets/s")
    cpu = max(_decode_rate(one_byte, time.process_time)[0] for _ in range(3))
    print(f"decode_one_byte_per_feed_cpu: {cpu:.0f} packets/s (per CPU second, best of 3; "
          "goal 10000)")

    t0 = time.perf_counter()
    m = 50000
    for k in range(m):
        commands.vel(0.001 * (k % 2000))
        commands.rvel(-0.0001 * (k % 3000))
    dt = time.perf_counter() - t0
    print(f"encode_commands: {2 * m / dt:.0f} commands/s (vel+rvel)")

    sips = [_sip(k) for k in range(5000)]
    t0 = time.perf_counter()
    for s in sips:
        encode_sip(s)
    dt = time.perf_counter() - t0
    print(f"encode_sip: {len(sips) / dt:.0f} SIPs/s (full {sip_len}-byte PowerBot SIP)")


if __name__ == "__main__":
    main()
