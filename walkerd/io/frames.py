"""Raw frames as the bus delivers them, decoded by :class:`firmware_protocol.Receiver` into
typed frames: the loop, the replay of tick recordings and the replay of bus logs decode the
same way."""

from __future__ import annotations

from firmware_protocol import Frame, Receiver
from walkerd.io.bus import RxFrame


def frame_counts(rx: Receiver) -> dict[str, dict[str, int]]:
    """Frames per message and status since start, frames lost, and unknown ids."""
    out = {
        m.name: {**{st.name.lower(): n for st, n in m.counts.items() if n}, "lost": m.lost}
        for m in rx.stats().values()
    }
    out["unknown_id"] = {"received": rx.unknown}
    return out


def decode_raw(rx: Receiver, raw: list[RxFrame], t: float) -> tuple[Frame, ...]:
    """Decode raw frames (error frames left out) at time ``t``: the loop and replay."""
    decode = rx.decode  # positional: (arbitration_id, data, timestamp, is_extended_id)
    return tuple(
        [decode(f.frame_id, f.data, t, f.is_extended_id) for f in raw if not f.is_error_frame]
    )
