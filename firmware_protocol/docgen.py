"""The Markdown reference page of the protocol (``docs/protocol.md``), from the DBC."""

from __future__ import annotations

import math

from .busload import BITRATES, LOAD_LIMIT, bus_load, frame_bits, message_loads
from .database import E2E_SIGNALS, HEARTBEAT_BASE_ID, MessageDef, Protocol, SignalDef
from .e2e import COUNTER_MODULUS, MAX_COUNTER

REGENERATE = "python -m firmware_protocol.generate"


def _ms(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds * 1000:g} ms"


def _num(x: float) -> str:
    return str(int(x)) if x == int(x) else f"{x:g}"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _bits(s: SignalDef) -> str:
    end = s.start + s.length - 1
    return f"{s.start}" if s.length == 1 else f"{s.start}..{end}"


def _signal_row(s: SignalDef) -> str:
    kind = ("int" if s.signed else "uint") + str(s.length)
    unit = s.unit or "-"
    if s.choices:
        values = ", ".join(f"{k} {v}" for k, v in s.choices.items())
        rng = f"{{{values}}}"
    elif s.log2:  # the DBC range is of the logarithm: give both
        unit = f"log2({s.unit})"
        rng = f"{_num(math.log2(s.minimum))} .. {_num(math.log2(s.maximum))}"
        rng += f" ({s.minimum:.3g} .. {s.maximum:.3g} {s.unit})"
    else:
        rng = f"{_num(s.minimum)} .. {_num(s.maximum)}"
    desc = s.comment
    if s.name in E2E_SIGNALS:
        desc = "E2E P11 CRC (byte 0)" if s.start == 0 else f"E2E P11 alive counter 0..{MAX_COUNTER}"
    if "CountsPerRev" in s.attributes:
        desc += f" Resolution {s.attributes['CountsPerRev']} counts per wheel revolution."
    if s.log2:
        sign = "-" if s.offset < 0 else "+"
        desc += (
            f" Logarithmic (Log2Coded): {s.name} = 2^(raw * {s.scale:g} {sign} {abs(s.offset):g})"
            f" {s.unit}."
        )
    return (
        f"| `{s.name}` | {_bits(s)} | {kind} | {s.scale:g} | {s.offset:g} | {unit} "
        f"| {_cell(rng)} | {_cell(desc.strip())} |"
    )


def _timing(m: MessageDef, e2e: str) -> str:
    if m.cycle_time is None:
        return f"- sent on event (no period, no timeout), E2E {e2e}"
    if m.timeout is None:
        return (
            f"- period {_ms(m.cycle_time)} while its sender has data (CyclicIfActive), no"
            f" timeout (its absence is not a fault), E2E {e2e}"
        )
    return f"- period {_ms(m.cycle_time)}, timeout {_ms(m.timeout)}, E2E {e2e}"


def _message_section(m: MessageDef) -> list[str]:
    e2e = f"Profile 11, DataID 0x{m.e2e_data_id:04X}" if m.e2e_data_id is not None else "none"
    lines = [
        f"### {m.name} (0x{m.frame_id:03X})",
        "",
        _cell(m.comment),
        "",
        f"- id 0x{m.frame_id:03X} ({m.frame_id}), {m.length} bytes, sender {', '.join(m.senders)},"
        f" receivers {', '.join(m.receivers) or '-'}",
        _timing(m, e2e),
        "",
        "| signal | bits | type | scale | offset | unit | range | description |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    lines += [_signal_row(s) for s in m.signals]
    used = sum(s.length for s in m.signals)
    lines += ["", f"{used} of {8 * m.length} bits used; unused bits are sent as 0 and ignored.", ""]
    return lines


def _busload_section(protocol: Protocol) -> list[str]:
    loads = message_loads(protocol)
    lines = [
        "## Bus load",
        "",
        "Cyclic messages at their DBC periods (event messages not counted). Frame bits:"
        " 47 + 8 n for n data bytes (11-bit id, intermission included); worst-case bit"
        " stuffing adds floor((34 + 8 n - 1) / 4) (Davis et al., 2007).",
        "",
        "| message | bytes | frames/s | payload bytes/s | bits/frame (worst) | bit/s (worst) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for x in loads:
        lines.append(
            f"| {x.name} | {x.length} | {x.frames_per_s:g} | {x.payload_bytes_per_s:g} "
            f"| {frame_bits(x.length)} | {x.bits_per_s_worst:g} |"
        )
    lines.append(
        f"| **total** | | {sum(x.frames_per_s for x in loads):g} "
        f"| {sum(x.payload_bytes_per_s for x in loads):g} | "
        f"| {sum(x.bits_per_s_worst for x in loads):g} |"
    )
    lines += [
        "",
        "| bit rate | load, no stuffing | load, worst-case stuffing |",
        "| --- | --- | --- |",
    ]
    for rate in BITRATES:
        lines.append(
            f"| {rate // 1000} kbit/s | {100 * bus_load(protocol, rate, False):.1f} % "
            f"| {100 * bus_load(protocol, rate):.1f} % |"
        )
    lines += [
        "",
        f"Limit for the default configuration: {100 * LOAD_LIMIT:.0f} % at 500 kbit/s"
        " (checked by the tests).",
        "",
    ]
    return lines


E2E_TEXT = f"""\
## End-to-end protection

Every safety-relevant message follows **AUTOSAR E2E Profile 11** (the CAN profile of
AUTOSAR R19-11 and later) exactly, with DataIDMode **BOTH** and the E2E header at byte
offset 0. The only message without it is `ControllerStatus`, read by monitoring tools
and acted on by no node.

| bits | field | content |
| --- | --- | --- |
| 0..7 | `e2e_crc` | CRC (poly 0x1D) of: DataID low, DataID high, bytes 1..n-1 |
| 8..11 | `e2e_counter` | alive counter 0..{MAX_COUNTER}, +1 per frame, then 0; 15 invalid |
| 12.. | payload | the message's signals |

- CRC: the CRC-8/SAE-J1850 polynomial 0x1D, no reflection (CRC-8/SAE-J1850 proper:
  init 0xFF, xorout 0xFF, check value 0x4B for the ASCII bytes `123456789`). As in
  AUTOSAR, which chains `Crc_CalculateCRC8(.., StartValue 0xFF, IsFirstCall FALSE)` over
  the DataID and data and xors the result with 0xFF, the effective register start is
  0x00 and there is no final xor.
- The 16-bit DataID (DBC attribute `E2EDataID`, unique per message) is not sent; it
  makes a frame of one message fail the CRC of any other (masquerade).
- Counter: the sender's first frame carries 0. The receiver takes the difference
  modulo {COUNTER_MODULUS} to the last accepted counter: 1 is OK, 0 is a repeat, k > 1
  means k - 1 frames lost. {MAX_COUNTER} or more consecutive losses wrap around and
  are caught by the message timeout instead.
- Cross-checked in the tests against the AUTOSAR Profile 11 example vectors (DataID
  0x123, eight zero bytes: CRC 0xCC with counter 0, 0x91 with counter 1) and against
  the `autosar-e2e` package (`e2e.p11`), which the runtime does not depend on.

### Receiver classification

Checks in this order; each frame gets exactly one status (`firmware_protocol.FrameStatus`;
the C helper `walker_e2e_p11_verify` / `walker_e2e_p11_sequence` gives the same).
No check raises; values of a frame that is not fresh are never delivered. In AUTOSAR
terms (`E2E_P11Check`, MaxDeltaCounter = 14): `OK` is OK, `SKIPPED` is OKSOMELOST,
`REPEATED` is REPEATED, `CRC_ERROR` is ERROR; WRONGSEQUENCE cannot occur, the
application judges `lost` itself.

| status | condition | values delivered | counter state |
| --- | --- | --- | --- |
| `UNKNOWN_ID` | id not in the DBC, or an extended id | no | - |
| `WRONG_LENGTH` | data length differs from the DBC | no | kept |
| `CRC_ERROR` | E2E CRC mismatch | no | kept |
| `OUT_OF_RANGE` | counter 15, or a raw value outside its DBC range or VAL_ table | no | kept |
| `REPEATED` | counter equal to the last accepted one | no | kept |
| `SKIPPED` | counter advanced by k > 1 (`lost` = k - 1) | yes (fresh) | updated |
| `OK` | counter advanced by 1, first frame, or unprotected message | yes (fresh) | updated |

A discarded frame does not update the counter state, so the next good frame of that
message is reported `SKIPPED` with the discarded frames counted as lost.

### Timeouts

Each cyclic message has a period (`GenMsgCycleTime`) and a receiver timeout
(`GenMsgTimeoutTime`, ms), both DBC attributes. A receiver that has had no fresh frame of
a message for its timeout treats the message as lost (`Receiver.expired(now)` in Python);
the brake node enters its own fallback when `BrakeCommand` times out. Event messages
(`GenMsgSendType` = Event) have neither. A message sent at its period only while its
sender has data (`GenMsgSendType` = CyclicIfActive: `PoseFix`, while the localiser has a
fix) has a period and no timeout: its absence is never a fault. The bus load counts it at
its period (the worst case).
"""


USAGE_TEXT = """\
## Using the codecs

Python (`firmware_protocol`, no python-can inside; the daemon's io layer passes
`msg.arbitration_id`, `msg.data`, `msg.timestamp`, `msg.is_extended_id`):

```python
from firmware_protocol import E2ESender, Receiver, load

proto = load()                                   # walker.dbc, parsed once
tx, rx = E2ESender(proto), Receiver(proto, node="PC")
frame_id, data = tx.encode("BrakeCommand",
                           {"mode": "GUIDE", "K_r": 1.2, "K_l": 0.8, "torque_limit": 6.0})
frame = rx.decode(arbitration_id, data, timestamp=t)   # never raises
if frame.fresh:                                  # OK or SKIPPED
    use(frame.signals)                           # SI units of the tables below
stale = rx.expired(now)                          # messages past their DBC timeout
```

Enumerations come from the VAL_ tables: `proto.enum("BrakeCommand", "mode").GUIDE`.
Encoding raises `EncodeError` for a missing, unknown, non-finite or out-of-range value
(a sender validates before it sends); rounding is to nearest, ties away from zero.

C (`firmware_protocol/c/`): `walker.h` / `walker.c` are generated by
`cantools generate_c_source --use-round` (pack / unpack, `*_encode` / `*_decode`
scaling with the same rounding as Python, `*_is_in_range`, frame ids, lengths, cycle
times, `*_CHOICE` values); `walker_protocol.h` (generated here) adds the E2E DataIDs,
timeouts and node ids; `e2e.h` / `e2e.c` (hand-written) protect and check frames.
Both compile with `gcc -std=c99 -Wall -Wextra -Werror`. A receiver calls
`walker_e2e_p11_verify`, then `walker_<msg>_unpack` and the `*_is_in_range` checks (and
the `*_CHOICE` values for enumerations), then `walker_e2e_p11_sequence`, the order of
the table above. `test_vectors.c` is the cross-language harness run by the tests.
"""


def render(protocol: Protocol) -> str:
    """The reference page, as committed in ``docs/protocol.md``."""
    lines = [
        "# Walker CAN protocol",
        "",
        f"<!-- Generated from firmware_protocol/{protocol.path.name} by `{REGENERATE}`."
        " Do not edit: the tests fail when this page and the DBC differ. -->",
        "",
        f"Generated from `firmware_protocol/{protocol.path.name}`, the single source of truth"
        " of the walker bus; the Python codec (`firmware_protocol`) and the C codec"
        " (`firmware_protocol/c/`) are derived from it. Regenerate the C code and this"
        f" page with `{REGENERATE}` (check only: `{REGENERATE} --check`).",
        "",
        f"Classical CAN, 11-bit ids, {protocol.bitrate // 1000} kbit/s (DBC `Baudrate`),"
        " Intel (little-endian) signals; physical value = raw * scale + offset, SI units;"
        " a logarithmic signal (DBC attribute `Log2Coded`, unit `log2(u)`) carries the"
        " base-2 logarithm, physical value = 2^(raw * scale + offset) u: the Python codec"
        " decodes and encodes that value, the C `*_decode` / `*_encode` the logarithm"
        " (`walker_protocol.h` marks these signals `_LOG2`).",
        "",
        "## Nodes",
        "",
        "| node | node id | heartbeat id | description |",
        "| --- | --- | --- | --- |",
    ]
    comments = {n.name: n.comment or "" for n in protocol.database.nodes}
    for node, node_id in protocol.nodes.items():
        lines.append(
            f"| {node} | {node_id} | 0x{HEARTBEAT_BASE_ID + node_id:03X} "
            f"| {_cell(comments[node])} |"
        )
    lines += [
        "",
        "## Messages",
        "",
        "| message | id | bytes | sender | receivers | period | timeout | E2E DataID |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for m in protocol.messages:
        data_id = f"0x{m.e2e_data_id:04X}" if m.e2e_data_id is not None else "-"
        period = _ms(m.cycle_time) if m.cycle_time is not None else "event"
        if m.cycle_time is not None and m.timeout is None:
            period += " (if active)"
        lines.append(
            f"| [{m.name}](#{m.name.lower()}-0x{m.frame_id:03x}) | 0x{m.frame_id:03X} | {m.length} "
            f"| {', '.join(m.senders)} | {', '.join(m.receivers) or '-'} | {period} "
            f"| {_ms(m.timeout)} | {data_id} |"
        )
    lines += ["", E2E_TEXT, USAGE_TEXT, "## Message reference", ""]
    for m in protocol.messages:
        lines += _message_section(m)
    lines += _busload_section(protocol)
    return "\n".join(lines).rstrip() + "\n"
