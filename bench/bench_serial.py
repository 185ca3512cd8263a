"""Benchmark: EPOS2 link over a pseudo-terminal (driver against the emulator).

One cycle = write 0x2030 + read 0x6064, 0x2028, 0x2027, 0x6041 (Epos2Device.cycle): five
ReadObject/WriteObject transactions.  Prints cycles/s and per-transaction latency p50/p99.

A pty does not throttle to the baud rate, so the raw figure is an upper bound set by the
kernel and Python.  The ``--paced`` run makes the emulator pace its own transmissions at
115200 8N1 (half of the wire time); the theoretical figure from the byte counts of docs/hardware.md
§1.11 (24 bytes per V1 transaction, 10 bits per byte) is printed alongside.

    PYTHONPATH=robbit_control:robbit_sim python bench/bench_serial.py [--seconds 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

from robbit_control.epos2 import Epos2Client, Epos2Device
from robbit_sim.emulators.epos2_emulator import Epos2Emulator

BAUD = 115200
V1_BYTES = 24  # per ReadObject / WriteObject, both directions, docs/hardware.md
V2_BYTES = 24  # read: 10 + 14, write: 14 + 10 (no handshake)
PER_CYCLE = 5


def run(seconds: float, framing: str, paced: bool, processing_delay: float) -> dict:
    with Epos2Emulator(
        framing_name=framing, processing_delay=processing_delay, baud=BAUD if paced else None
    ) as emu:
        client = Epos2Client(emu.port, baud=BAUD, framing_name=framing, timeout=0.5)
        with Epos2Device(client) as device:
            client.stats.latencies.clear()
            cycles, start = 0, time.perf_counter()
            while time.perf_counter() - start < seconds:
                device.cycle(cycles % 1000)
                cycles += 1
            elapsed = time.perf_counter() - start
            latencies = sorted(client.stats.latencies)
    q = statistics.quantiles(latencies, n=100)
    return {
        'cycles_per_s': cycles / elapsed,
        'p50_ms': q[49] * 1e3,
        'p99_ms': q[98] * 1e3,
        'transactions': client.stats.transactions,
        'failures': client.stats.failures,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=3.0)
    args = parser.parse_args()
    wire_tx = V1_BYTES * 10 / BAUD
    print(
        f'theoretical V1 at {BAUD} 8N1: {wire_tx * 1e3:.2f} ms per transaction on the wire, '
        f'{1 / (PER_CYCLE * wire_tx):.0f} cycles/s before turnarounds and EPOS2 processing '
        f'(real adapters add up to 4 turnarounds x latency timer per transaction)'
    )
    print(
        f'theoretical V2 at 1 Mbaud (USB): {V2_BYTES * 10 / 1e6 * 1e3:.2f} ms per '
        f'transaction, {1e6 / (PER_CYCLE * V2_BYTES * 10):.0f} cycles/s on the wire'
    )
    for framing, paced, delay in (
        ('rs232_v1', False, 0.0),
        ('rs232_v1', False, 0.0005),
        ('rs232_v1', True, 0.0005),
        ('usb_v2', False, 0.0005),
    ):
        result = run(args.seconds, framing, paced, delay)
        label = (
            f'{framing:8s} {"paced 115200" if paced else "unpaced pty  "} '
            f'processing {delay * 1e3:.1f} ms'
        )
        print(
            f'{label}: {result["cycles_per_s"]:7.1f} cycles/s, transaction p50 '
            f'{result["p50_ms"]:.3f} ms p99 {result["p99_ms"]:.3f} ms '
            f'({result["transactions"]} transactions, {result["failures"]} failures)'
        )


if __name__ == '__main__':
    main()
