"""Bench of the walker protocol codec: decode / encode cost per frame, ours vs cantools.

Run: ``.venv/bin/python bench/bench_protocol.py [--repeats N] [--batch N]``. Prints a table
and writes ``bench/results/protocol.json``. Each sample times a batch of calls with
``time.perf_counter_ns`` (wall) and ``time.thread_time_ns`` (CPU); median and p99 are
over the samples, in microseconds per call.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

from provenance import provenance  # bench/provenance.py, beside this script

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from firmware_protocol import E2ESender, MessageCodec, Receiver, load  # noqa: E402

MESSAGES = {
    "EncoderData": {"fault_r": 0, "fault_l": 0, "counts_r": -123456, "counts_l": 654321},
    "HandleForce": {"valid": 1, "saturated": 0, "force": 23.45},
    "BrakeCommand": {"mode": 1, "K_r": 1.2345, "K_l": 0.5, "torque_limit": 6.0},
    "BrakeStatus": {
        "mode": 1, "torque_r": 1.5, "torque_l": -0.25, "fallback_active": 0,
        "fallback_reason": 0, "fault_servo_r": 0, "fault_servo_l": 0, "fault_overcurrent": 0,
        "fault_overtemperature": 0, "fault_undervoltage": 0, "fault_position_sensor": 0,
    },
    "Heartbeat_BRAKE": {"node_id": 4, "state": 5},
}  # fmt: skip


def measure(fn: Callable[[int], object], repeats: int, batch: int) -> dict[str, float]:
    """Median / p99 µs per call of ``fn(i)`` over ``repeats`` batches of ``batch`` calls."""
    for i in range(batch):  # warm-up
        fn(i)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        for i in range(batch):
            fn(i)
        t1, c1 = time.perf_counter_ns(), time.thread_time_ns()
        wall.append((t1 - t0) / batch / 1000)
        cpu.append((c1 - c0) / batch / 1000)
    wall.sort()
    return {
        "median_us": statistics.median(wall),
        "p99_us": wall[min(len(wall) - 1, int(0.99 * len(wall)))],
        "cpu_median_us": statistics.median(cpu),
    }


def bench(repeats: int, batch: int) -> list[dict[str, object]]:
    proto = load()
    db = proto.database
    rows: list[dict[str, object]] = []
    for name, values in MESSAGES.items():
        m = proto.message(name)
        cm = db.get_message_by_name(name)
        codec = MessageCodec(m)
        tx = E2ESender(proto)
        frames = [tx.encode(name, values).data for _ in range(15)]  # counters 0..14
        rx = Receiver(proto)
        fid = m.frame_id
        full = {**values, "e2e_crc": frames[0][0], "e2e_counter": 0}
        cases: dict[str, Callable[[int], object]] = {
            "decode: Receiver.decode (E2E + range + classify)": (
                lambda i, rx=rx, fid=fid, frames=frames: rx.decode(fid, frames[i % 15])
            ),
            "decode: MessageCodec.decode (payload + range)": (
                lambda i, codec=codec, d=frames[0]: codec.decode(d)
            ),
            "decode: cantools Message.decode": (
                lambda i, cm=cm, d=frames[0]: cm.decode(d, decode_choices=False)
            ),
            "decode: cantools Database.decode_message": (
                lambda i, fid=fid, d=frames[0]: db.decode_message(fid, d, decode_choices=False)
            ),
            "encode: E2ESender.encode (range + E2E)": (
                lambda i, tx=tx, name=name, values=values: tx.encode(name, values)
            ),
            "encode: cantools Message.encode (no E2E)": (
                lambda i, cm=cm, full=full: cm.encode(full, strict=True)
            ),
        }
        for case, fn in cases.items():
            rows.append({"message": name, "case": case, **measure(fn, repeats, batch)})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=300)
    parser.add_argument("--batch", type=int, default=100)
    parser.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "protocol.json")
    args = parser.parse_args(argv)
    prov = provenance()
    rows = bench(args.repeats, args.batch)
    width = max(len(str(r["case"])) for r in rows)
    print(f"{'message':<16} {'case':<{width}} {'median µs':>10} {'p99 µs':>8} {'cpu µs':>8}")
    for r in rows:
        print(
            f"{r['message']:<16} {r['case']:<{width}} {r['median_us']:>10.2f} "
            f"{r['p99_us']:>8.2f} {r['cpu_median_us']:>8.2f}"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "processor": platform.processor(),
        "repeats": args.repeats,
        "batch": args.batch,
    }
    args.out.write_text(
        json.dumps({"meta": meta, "provenance": prov, "results": rows}, indent=2) + "\n"
    )
    print(f"wrote {args.out.relative_to(REPO) if args.out.is_relative_to(REPO) else args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
