"""walker-config: dump, validate, diff, write; the running daemon's config over its socket."""

from __future__ import annotations

import dataclasses
import json
import threading
from pathlib import Path

import pytest
import yaml
from testkit import ROOT

from walkerd.cli.walker_config import main
from walkerd.config import WalkerConfig, load_config
from walkerd.io.control_socket import ControlServer


def run(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_dump_is_the_effective_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "dump", ROOT / "config" / "walkerd.yaml")
    assert code == 0
    p = tmp_path / "dumped.yaml"
    p.write_text(out)
    assert load_config(p) == load_config(ROOT / "config" / "walkerd.yaml")
    code, out, _ = run(capsys, "dump", "--json")
    assert json.loads(out)["controller"]["Kc"] == [0.08, 0.08]


def test_write_then_diff(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "tuned.yaml"
    code, _, _ = run(
        capsys,
        "write",
        out,
        "--set",
        "controller.v_bar=0.25",
        "--set",
        "path.turning_radius=2.5",
        "--set",
        "controller.Kc=[0.1, 0.1]",
    )
    assert code == 0
    cfg = load_config(out)
    assert (cfg.controller.v_bar, cfg.path.turning_radius, cfg.controller.Kc) == (
        0.25,
        2.5,
        (0.1, 0.1),
    )
    code, text, _ = run(capsys, "diff", out, "--json", "--exit-code")
    assert code == 1
    assert sorted(map(tuple, json.loads(text))) == sorted(
        [
            ("controller.v_bar", 0.25, 0.3),
            ("controller.Kc", [0.1, 0.1], [0.08, 0.08]),
            ("path.turning_radius", 2.5, 2.0),
        ]
    )
    code, text, _ = run(capsys, "diff", ROOT / "config" / "walkerd.yaml")
    assert code == 0 and text.strip() == "no differences"


@pytest.mark.parametrize(
    "setting, match",
    [
        ("controller.p_min=0.4", "p_min (0.4) must be below p_max"),
        ("controller.speed=1", "unknown key"),
        ("controller.v_bar=fast", "must be a number"),
    ],
)
def test_write_refuses_invalid_and_writes_nothing(
    tmp_path: Path, setting: str, match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "bad.yaml"
    code, _, err = run(capsys, "write", out, "--set", setting)
    assert code == 2 and match in err and not out.exists()


def test_validate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"controller": {"rho_d": 1.5}}))
    code, out, _ = run(capsys, "validate", ROOT / "config" / "walkerd.yaml", bad, "--json")
    res = json.loads(out)
    assert code == 1 and res[str(ROOT / "config" / "walkerd.yaml")] is None
    assert "controller.rho_d" in res[str(bad)]


def test_running_daemon_config(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], cfg: WalkerConfig
) -> None:
    sock = str(tmp_path / "ctl.sock")
    server = ControlServer(sock)
    running = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, v_bar=0.28))
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            server.poll(lambda req: {"ok": True, "config": dataclasses.asdict(running)})
            stop.wait(0.005)

    th = threading.Thread(target=serve)
    th.start()
    try:
        code, out, _ = run(capsys, "running", "--socket", sock, "--json")
        assert code == 0 and json.loads(out)["controller"]["v_bar"] == 0.28
        code, out, _ = run(capsys, "diff", "running", "--socket", sock, "--json")
        assert code == 0 and json.loads(out) == [["controller.v_bar", 0.28, 0.3]]
    finally:
        stop.set()
        th.join()
        server.close()
    code, _, err = run(capsys, "running", "--socket", sock)
    assert code == 2 and "cannot reach walkerd" in err
