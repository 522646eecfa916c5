"""C / Python cross-language vectors: the generated C codec and the C E2E helper agree
with the Python codec and receiver, both ways, E2E bytes included."""

from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import pytest
from protocol_cvectors import make_sequences, make_vectors, render
from protocol_strategies import within_one_step

from firmware_protocol import FrameStatus, Protocol, Receiver
from firmware_protocol.cgen import C_DIR

pytestmark = pytest.mark.slow  # gcc builds the C codec and its vector test (seconds)
GCC = shutil.which("gcc")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
SOURCES = ["walker.c", "e2e.c", "test_vectors.c"]


@pytest.fixture(scope="module")
def c_run(proto: Protocol, tmp_path_factory: pytest.TempPathFactory):
    if GCC is None:
        pytest.skip("gcc not installed")
    tmp: Path = tmp_path_factory.mktemp("cvectors")
    rng = random.Random(20240611)
    vectors = make_vectors(proto, per_message=25, rng=rng)
    sequences = make_sequences(proto, rng)
    (tmp / "vectors.inc").write_text(render(proto, vectors, sequences))
    exe = tmp / "test_vectors"
    build = subprocess.run(
        [
            GCC,
            *CFLAGS,
            f"-I{C_DIR}",
            f"-I{tmp}",
            *(str(C_DIR / s) for s in SOURCES),
            "-lm",
            "-o",
            str(exe),
        ],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    return vectors, sequences, run


def test_c_side_passes(c_run) -> None:
    _, _, run = c_run
    fails = [line for line in run.stdout.splitlines() if line.startswith("FAIL")]
    assert not fails, "\n".join(fails[:20])
    assert run.returncode == 0 and run.stdout.rstrip().endswith("DONE 0"), run.stdout[-2000:]


def test_c_encoded_frames_decode_in_python(c_run, proto: Protocol) -> None:
    vectors, _, run = c_run
    frames = {}
    for line in run.stdout.splitlines():
        if line.startswith("FRAME "):
            _, name, idx, hexdata = line.split()
            frames[(name, int(idx))] = bytes.fromhex(hexdata)
    assert len(frames) == len(vectors)
    for v in vectors:
        m = proto.message(v.message)
        data = frames[(v.message, v.index)]
        assert data == v.data, (v.message, v.index)
        got = Receiver(proto).decode(m.frame_id, data)
        assert got.status is FrameStatus.OK and got.counter == v.counter
        for s in m.payload_signals:
            assert within_one_step(s, got.signals[s.name], v.values[s.name]), (v.message, s.name)


def test_c_classifies_like_python(c_run) -> None:
    _, sequences, run = c_run
    got = {}
    for line in run.stdout.splitlines():
        if line.startswith("STATUS "):
            _, name, idx, status, lost = line.split()
            got[(name, int(idx))] = (status, int(lost))
    want = {
        (name, i): (f.status.name, f.lost)
        for name, seq in sequences.items()
        for i, f in enumerate(seq)
    }
    assert got == want
    statuses = {s for s, _ in want.values()}
    assert statuses == {s.name for s in FrameStatus} - {"UNKNOWN_ID"}
