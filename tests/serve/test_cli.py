"""``mavp serve``'s refusals are one clear line, without a traceback."""

from __future__ import annotations

import sys

import pytest

from mavp.cli.main import main


def _fails(monkeypatch, capsys, *args) -> str:
    monkeypatch.setattr(sys, "argv", ["mavp", "serve", *map(str, args)])
    with pytest.raises(SystemExit) as info:
        main()
    err = capsys.readouterr().err
    assert info.value.code == 2 and "Traceback" not in err, err
    return err


def test_refusals_are_clear(run, tmp_path, monkeypatch, capsys):
    assert "--allow-remote" in _fails(monkeypatch, capsys, run, "--host", "0.0.0.0", "--port", "0")
    assert "not a folder" in _fails(monkeypatch, capsys, tmp_path / "nope")
    assert "needs a map-frame base pose" in _fails(monkeypatch, capsys, run, "--pose-source", "odometry", "--port", "0")
    # trained in memory: no dataset, no map to localise in
    assert "mavp: error:" in _fails(monkeypatch, capsys, run, "--port", "0")


def test_print_config_hides_the_token(run, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["mavp", "serve", str(run), "--token", "a-long-secret", "--print-config"])
    with pytest.raises(SystemExit) as info:
        main()
    out = capsys.readouterr().out
    assert info.value.code == 0 and "a-long-secret" not in out and "token: '***'" in out and "dry_run: false" in out
