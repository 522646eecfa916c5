"""walker-replay on emulator-made logs: exact agreement, a tampered command, gaps, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from testkit import PROTO, call_json

from firmware_protocol import MessageCodec
from walkerd.cli.walker_replay import main
from walkerd.tuning import log_replay as rc
from walkerd.tuning.logs import read_log

from .conftest import Walk, drop_commands, drop_window

HALF_LSB = 0.5 * 5e-5  # BrakeCommand gain resolution (DBC scale), halved


def test_recording_replays_bit_identically(
    walk: Walk, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, r, _ = call_json(main, capsys, walk.rec, "--out", tmp_path)
    assert code == 0 and r["identical"] and r["comparison"] == "bit-identical"
    assert r["ticks"] == r["agree"] == walk.run.loop.stats.ticks
    assert r["gain_error_max_abs"] == 0.0
    for f in ("comparison.csv", "summary.json", "path.png", "timeline.png"):
        assert (tmp_path / f).stat().st_size > 0
    assert (tmp_path / "path.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("fmt", ["log", "asc", "blf"])
def test_can_log_reconstruction_agrees_with_every_command(
    walk: Walk, fmt: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code, r, _ = call_json(main, capsys, getattr(walk, fmt), "--scenario", walk.scenario_file)
    assert code == 0, r["first_divergence"]
    assert r["first_divergence"] is None and r["complete"]
    assert r["ticks"] == r["compared"] == r["agree"] == walk.run.loop.stats.ticks + 1
    assert r["gain_error_max_abs"] <= HALF_LSB + 1e-12  # only the DBC quantisation


def test_reconstructed_ticks_are_the_daemons_ticks(walk: Walk) -> None:
    ticks = rc.reconstruct_ticks(read_log(walk.log), PROTO)
    outs = walk.run.outputs
    # (a log's times are from its first frame, sent at walk.run.origin of the daemon's clock)
    assert [t.t for t in ticks[:-1]] == pytest.approx(
        [o.t - walk.run.origin for o in outs], abs=1e-6
    )
    # Inputs: the frames the daemon drained in each tick (its recording is the truth).
    recorded = [[(f.frame_id, f.data) for f in r.frames] for r in read_log(walk.rec).ticks]
    assert [[(f.frame_id, f.data) for f in t.frames] for t in ticks[:-1]] == recorded


def test_a_changed_command_is_the_first_divergence(
    walk: Walk, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    codec = MessageCodec(PROTO.message("BrakeCommand"))
    lines = walk.log.read_text().splitlines(keepends=True)
    k, target = -1, 1500  # the 1500th BrakeCommand, t = 14.99 s, GUIDING
    for i, line in enumerate(lines):
        if " 100#" in line:
            k += 1
            if k == target:
                data = bytes.fromhex(line.split("#")[1].split()[0])
                sig, _ = codec.decode(data)
                sig = {**sig, "K_r": sig["K_r"] + 0.01}
                new = codec.encode(sig, data[1] & 0x0F)
                lines[i] = line.replace(data.hex().upper(), new.hex().upper())
                break
    bad = tmp_path / "changed.log"
    bad.write_text("".join(lines))
    code, r, _ = call_json(main, capsys, bad, "--scenario", walk.scenario_file)
    assert code == 1 and not r["identical"]
    d = r["first_divergence"]
    assert d["index"] == target and d["t"] == pytest.approx(walk.run.outputs[target].t)
    assert d["sent"]["K"][0] == pytest.approx(d["replayed"]["K_as_sent"][0] + 0.01, abs=1e-9)
    assert r["agree"] == r["compared"] - 1


def test_gaps_make_the_result_incomplete(
    walk: Walk, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gapped = tmp_path / "gap.log"
    drop_window(walk.log, gapped, 10.0, 11.5)
    out = tmp_path / "out"
    code, r, _ = call_json(
        main, capsys, gapped, "--scenario", walk.scenario_file, "--out", out, "--no-plots"
    )
    assert code == 1 and not r["complete"] and not r["identical"]
    assert {g["message"] for g in r["gaps"]} >= {"EncoderData", "BrakeCommand"}
    saved = json.loads((out / "summary.json").read_text())
    assert saved["complete"] is False and saved["gaps"] == r["gaps"]
    # The replay saw the encoder go silent, the daemon had not: it diverges in the gap.
    assert 10.0 <= r["first_divergence"]["t"] <= 11.6


def test_unknown_frames_are_counted_and_ignored(
    walk: Walk, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = walk.log.read_text().splitlines(keepends=True)
    extra = tmp_path / "foreign.log"
    with extra.open("w") as fo:
        for i, line in enumerate(lines):
            fo.write(line)
            if i % 100 == 0:
                fo.write(line.split(")")[0] + ") vcan0 5A5#DEADBEEF R\n")
    code, r, _ = call_json(main, capsys, extra, "--scenario", walk.scenario_file)
    assert code == 0 and r["identical"]
    assert r["log"]["unknown_ids"] == {"0x5A5": len(range(0, len(lines), 100))}


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda d: d / "missing.log", "no such file"),
        (lambda d: (d / "junk.blf").write_bytes(b"junk" * 50) and d / "junk.blf", "unreadable"),
    ],
)
def test_unreadable_log_exits_2_and_writes_nothing(
    tmp_path: Path, make, match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    p = make(tmp_path)
    out = tmp_path / "out"
    code, r, err = call_json(main, capsys, p, "--out", out)
    assert code == 2 and r == {} and match in err and err.count("\n") == 1
    assert not out.exists()


def test_no_goal_is_a_clear_error(walk: Walk, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = call_json(main, capsys, walk.log)
    assert code == 2 and "no goal" in err and "--scenario" in err


def test_no_brake_command_is_a_clear_error(
    walk: Walk, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "sensors.log"
    drop_commands(walk.log, p)
    code, _, err = call_json(main, capsys, p, "--scenario", walk.scenario_file)
    assert code == 2 and "no BrakeCommand" in err
