"""Generate ``vectors.inc`` for firmware_protocol/c/test_vectors.c from the DBC.

Python is the reference here: frames come from :class:`E2ESender`, statuses from
:class:`Receiver`. The C glue is derived from the DBC definitions and cantools' C naming.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from protocol_strategies import narrow_signals, random_values

from firmware_protocol import FrameStatus, MessageCodec, MessageDef, Protocol, Receiver, SignalDef
from firmware_protocol.cgen import c_name
from firmware_protocol.e2e import p11_crc


@dataclass
class Vector:
    """One frame encoded by Python from physical ``values``."""

    message: str
    index: int
    values: dict[str, float | int]
    counter: int | None
    data: bytes


@dataclass
class SeqFrame:
    """One frame of a receive sequence and its Python classification."""

    data: bytes
    status: FrameStatus
    lost: int


def _macro(m: MessageDef) -> str:
    return f"WALKER_{c_name(m.name).upper()}"


def _bytes(data: bytes) -> str:
    return "{" + ", ".join(f"0x{b:02x}" for b in data or b"\0") + "}"


def make_vectors(proto: Protocol, per_message: int, rng: random.Random) -> list[Vector]:
    out = []
    for m in proto.messages:
        codec = MessageCodec(m)
        for i in range(per_message):
            values = random_values(m, rng)
            counter = i % 15 if m.protected else None
            out.append(Vector(m.name, i, values, counter, codec.encode(values, counter)))
    return out


def make_sequences(proto: Protocol, rng: random.Random) -> dict[str, list[SeqFrame]]:
    out: dict[str, list[SeqFrame]] = {}
    for m in proto.messages:
        codec = MessageCodec(m)
        rx = Receiver(proto)
        frames: list[bytes] = []

        def good(counter: int | None, codec: MessageCodec = codec, m: MessageDef = m) -> bytes:
            return codec.encode(random_values(m, rng), counter)

        if m.protected:
            for c in (0, 1):
                frames.append(good(c))
            frames.append(frames[-1])  # repeated
            frames.append(good(4))  # two lost
            bad = bytearray(good(5))
            bad[rng.randrange(m.length)] ^= 1 << rng.randrange(8)
            frames.append(bytes(bad))  # CRC error
            frames.append(good(5)[: m.length - 1])  # wrong length
            frames.append(good(5) + b"\0")  # wrong length
            ctr15 = bytearray(good(5))
            ctr15[1] |= 0x0F
            ctr15[0] = p11_crc(ctr15, m.e2e_data_id)
            frames.append(bytes(ctr15))  # counter 15
            for s in narrow_signals(m):
                raw = codec.raw(random_values(m, rng))
                raw[s.name] = _invalid(s, rng)
                frames.append(codec.pack(raw, 5))  # out of range
            frames += [good(c % 15) for c in range(6, 20)]  # wraps 14 -> 0
        else:
            frames.append(good(None))
            frames.append(good(None)[:-1])
            for s in narrow_signals(m):
                raw = codec.raw(random_values(m, rng))
                raw[s.name] = _invalid(s, rng)
                frames.append(codec.pack(raw))
            frames.append(good(None))
        out[m.name] = []
        for data in frames:
            f = rx.decode(m.frame_id, data)
            out[m.name].append(SeqFrame(data, f.status, f.lost))
    return out


def _invalid(s: SignalDef, rng: random.Random) -> int:
    lo = -(1 << (s.length - 1)) if s.signed else 0
    hi = (1 << (s.length - 1)) - 1 if s.signed else (1 << s.length) - 1
    while True:
        r = rng.randint(lo, hi) if rng.random() < 0.5 else rng.choice([lo, hi])
        if (r not in s.choices) if s.choices else not s.raw_min <= r <= s.raw_max:
            return r


def _classifier(m: MessageDef) -> list[str]:
    n, M = c_name(m.name), _macro(m)
    lines = [
        f"static int classify_{n}(walker_e2e_rx_state_t *st, const uint8_t *d, size_t len,",
        "                         uint8_t *lost)",
        "{",
        f"    struct walker_{n}_t m;",
        "    uint8_t counter = 0u;",
        "    *lost = 0u;",
    ]
    if m.protected:
        lines += [
            "    {",
            f"        walker_e2e_status_t s = walker_e2e_p11_verify(d, len, {M}_LENGTH,",
            f"                                                     {M}_E2E_DATA_ID, &counter);",
            "        if (s != WALKER_E2E_OK) {",
            "            return from_e2e(s);",
            "        }",
            "    }",
        ]
    else:
        lines += [
            "    (void)st;",
            "    (void)counter;",
            f"    if (len != {M}_LENGTH) {{",
            "        return ST_WRONG_LENGTH;",
            "    }",
        ]
    lines.append(f"    (void)walker_{n}_unpack(&m, d, len);")
    for s in m.payload_signals:
        f = c_name(s.name)
        lines.append(f"    if (!walker_{n}_{f}_is_in_range(m.{f})) {{ return ST_OUT_OF_RANGE; }}")
        if s.choices:
            alts = " || ".join(
                f"m.{f} == {M}_{f.upper()}_{c_name(label).upper()}_CHOICE"
                for label in s.choices.values()
            )
            lines.append(f"    if (!({alts})) {{ return ST_OUT_OF_RANGE; }}")
    if m.protected:
        lines.append("    return from_e2e(walker_e2e_p11_sequence(st, counter, lost));")
    else:
        lines.append("    return ST_OK;")
    lines += ["}", ""]
    return lines


def _vector_fn(v: Vector, m: MessageDef, decoded: dict[str, float | int]) -> list[str]:
    n, M = c_name(m.name), _macro(m)
    tag = f'"{m.name}", {v.index}'
    lines = [
        f"static void vec_{n}_{v.index}(void)",
        "{",
        f"    static const uint8_t frame[{m.length}] = {_bytes(v.data)};",
        f"    struct walker_{n}_t m;",
        f"    struct walker_{n}_t o;",
        f"    uint8_t out[{m.length}];",
        "    memset(&m, 0, sizeof m);",
        "    memset(&o, 0, sizeof o);",
        f"    EXPECT_INT({tag}, walker_{n}_unpack(&m, frame, sizeof frame), 0);",
    ]
    raw = MessageCodec(m).raw(v.values)
    if m.protected:
        lines.append(f"    EXPECT_INT({tag}, m.e2e_crc, {v.data[0]});")
        lines.append(f"    EXPECT_INT({tag}, m.e2e_counter, {v.counter});")
    for s in m.payload_signals:
        f = c_name(s.name)
        lines.append(f"    EXPECT_INT({tag}, m.{f}, {raw[s.name]});")
        if s.log2:  # the C codec's value is the logarithm (walker_protocol.h: *_LOG2)
            lines.append(f"    EXPECT_INT({tag}, {M}_{f.upper()}_LOG2, 1);")
            lines.append(
                f"    EXPECT_DBL({tag}, exp2(walker_{n}_{f}_decode(m.{f})), "
                f"{decoded[s.name]!r}, 1e-12);"
            )
            lines.append(
                f"    o.{f} = walker_{n}_{f}_encode({math.log2(float(v.values[s.name]))!r});"
            )
            continue
        lines.append(
            f"    EXPECT_DBL({tag}, walker_{n}_{f}_decode(m.{f}), {decoded[s.name]!r}, 1e-9);"
        )
        lines.append(f"    o.{f} = walker_{n}_{f}_encode({float(v.values[s.name])!r});")
    lines.append(f"    EXPECT_INT({tag}, walker_{n}_pack(out, &o, sizeof out), {m.length});")
    if m.protected:
        lines.append(f"    walker_e2e_p11_protect(out, sizeof out, {M}_E2E_DATA_ID, {v.counter}u);")
    lines += [
        f"    print_frame({tag}, out, sizeof out);",
        f"    expect_bytes({tag}, out, frame, sizeof out);",
        "}",
        "",
    ]
    return lines


def _sequence_fn(m: MessageDef, seq: list[SeqFrame]) -> list[str]:
    n = c_name(m.name)
    lines = [f"static void seq_{n}(void)", "{"]
    for i, f in enumerate(seq):
        lines.append(f"    static const uint8_t f{i}[{max(len(f.data), 1)}] = {_bytes(f.data)};")
    lines += [
        "    walker_e2e_rx_state_t st;",
        "    uint8_t lost = 0u;",
        "    int s;",
        "    memset(&st, 0, sizeof st);",
    ]
    for i, f in enumerate(seq):
        lines.append(f"    s = classify_{n}(&st, f{i}, {len(f.data)}u, &lost);")
        lines.append(f'    report_status("{m.name}", {i}, s, lost, ST_{f.status.name}, {f.lost});')
    lines += ["}", ""]
    return lines


def render(proto: Protocol, vectors: list[Vector], sequences: dict[str, list[SeqFrame]]) -> str:
    lines = ["/* Generated by tests/protocol/protocol_cvectors.py: do not edit. */", ""]
    calls = []
    rx = Receiver(proto)
    for m in proto.messages:
        lines += _classifier(m)
    for v in vectors:
        m = proto.message(v.message)
        rx.reset()
        decoded = rx.decode(m.frame_id, v.data).signals
        lines += _vector_fn(v, m, dict(decoded))
        calls.append(f"    vec_{c_name(m.name)}_{v.index}();")
    for name, seq in sequences.items():
        lines += _sequence_fn(proto.message(name), seq)
        calls.append(f"    seq_{c_name(name)}();")
    lines += ["static void run_vectors(void)", "{", *calls, "}", ""]
    return "\n".join(lines)
