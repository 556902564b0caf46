"""Secrets never print; serving beyond this machine needs a token; weight files are never unpickled."""

from __future__ import annotations

import ast
import logging
import sys
from pathlib import Path

import pytest

from mavp.cli.main import main
from mavp.serve.assemble import ServeConfig, build_served_policy
from mavp.serve.client import PolicyClient, ServeError
from mavp.serve.server import PolicyServer, TransportConfig

SRC = Path(__file__).resolve().parents[2] / "src" / "mavp"
TOKEN = "tok-3f9a1c7e-secret"


def test_print_config_masks_a_token_from_a_config_file(run, tmp_path, monkeypatch, capsys):
    cfg = tmp_path / "serve.yaml"
    cfg.write_text(f"token: {TOKEN}\nport: 0\n")
    monkeypatch.setattr(sys, "argv", ["mavp", "serve", str(run), "--config", str(cfg), "--print-config"])
    with pytest.raises(SystemExit) as info:
        main()
    out = capsys.readouterr()
    assert info.value.code == 0 and TOKEN not in out.out + out.err and "token: '***'" in out.out, out


def test_the_token_is_not_in_the_transport_config_repr():
    assert TOKEN not in repr(TransportConfig(token=TOKEN)) and TOKEN not in str(TransportConfig(token=TOKEN))


def test_serving_beyond_this_machine_needs_a_token():
    with pytest.raises(ValueError, match="token"):
        TransportConfig(host="0.0.0.0", allow_remote=True)
    assert TransportConfig(host="0.0.0.0", allow_remote=True, token=TOKEN).allow_remote
    with pytest.raises(ValueError, match="string"):
        TransportConfig(token=12345678)


def test_no_log_line_carries_the_token(run, caplog):
    caplog.set_level(logging.DEBUG)  # every logger, websockets' handshake headers included
    srv = PolicyServer(build_served_policy(run, ServeConfig(pose_source="ground-truth")),
                       TransportConfig(port=0, token=TOKEN)).start()
    try:
        with pytest.raises(ServeError, match="HTTP 401"):
            PolicyClient(srv.uri, token=TOKEN + "-wrong")
        with PolicyClient(srv.uri, token=TOKEN) as client:
            assert client.ping() is not None
            with pytest.raises(ServeError, match="HTTP 401"):  # busy, but an unauthorised client is not told
                PolicyClient(srv.uri)
            with pytest.raises(ServeError, match="HTTP 503"):
                PolicyClient(srv.uri, token=TOKEN)
    finally:
        srv.shutdown()
    text = caplog.text + "\n".join(str(r.args) for r in caplog.records)
    assert "Authorization" in text or "refused" in text  # the handshake was logged ...
    assert TOKEN not in text  # ... without the secret


def _torch_loads(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "load"
                and isinstance(node.func.value, ast.Name) and node.func.value.id == "torch"):
            safe = any(k.arg == "weights_only" and isinstance(k.value, ast.Constant) and k.value.value is True
                       for k in node.keywords)
            yield node.lineno, safe


def test_every_torch_load_is_weights_only():
    """A weights file from a user is data: ``torch.load`` must not unpickle code from it."""
    unsafe = [f"{p.relative_to(SRC)}:{line}" for p in SRC.rglob("*.py") for line, safe in _torch_loads(p) if not safe]
    assert not unsafe, f"torch.load without weights_only=True: {unsafe}"
