"""Content checksums: a flipped byte in weights, a map's meta.json or a dataset file is refused
naming the file, and a missing checksum key is an error, not a skip (issue 30)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from tests.helpers.safety import one_line_error, run_mavp


def flip(path: Path, n: int, at: int | None = None) -> None:
    """Invert ``n`` bytes of ``path`` in place (same size), ending ``at`` (default: the end)."""
    data = bytearray(path.read_bytes())
    end = len(data) if at is None else at
    start = max(0, end - n)
    data[start:end] = bytes(b ^ 0xFF for b in data[start:end])
    path.write_bytes(bytes(data))


# ------------------------------------------------------------------------------ checkpoints
@pytest.fixture()
def run_copy(run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    return copy


def test_flipped_weights_are_refused_naming_the_file(run_copy, tmp_path, monkeypatch, capsys):
    from mavp.policy.checkpoint import CheckpointError, latest_checkpoint
    from mavp.policy.runtime import load_policy

    weights = latest_checkpoint(run_copy) / "model.safetensors"
    size = weights.stat().st_size
    flip(weights, 4096)
    assert weights.stat().st_size == size
    with pytest.raises(CheckpointError, match=r"model.safetensors: checksum mismatch"):
        load_policy(run_copy)
    code, _, err = run_mavp(monkeypatch, capsys, "eval", run_copy, "--rollouts", "1", "--out", tmp_path / "ev")
    one_line_error(code, err, str(weights), "checksum mismatch")
    code, _, err = run_mavp(monkeypatch, capsys, "policy", "verify", run_copy)
    one_line_error(code, err, str(weights), "checksum mismatch")


def test_resume_refuses_a_flipped_optimizer(run_copy, synthetic):
    from tests.helpers.safety import TINY

    from mavp.policy.checkpoint import CheckpointError, latest_checkpoint
    from mavp.policy.train import train_policy

    flip(latest_checkpoint(run_copy) / "optimizer.safetensors", 64)
    with pytest.raises(CheckpointError, match="optimizer.safetensors: checksum mismatch"):
        train_policy(synthetic, run_copy, variant="velocity", steps=4,
                     overrides={**TINY, "checkpoint_every": 2})


def test_an_edited_state_json_is_refused(run_copy):
    from mavp.policy.checkpoint import CheckpointError, latest_checkpoint
    from mavp.policy.runtime import load_policy

    path = latest_checkpoint(run_copy) / "state.json"
    state = json.loads(path.read_text())
    state["normalizer"] = json.loads(json.dumps(state["normalizer"]).replace("1", "2", 1))
    path.write_text(json.dumps(state))
    with pytest.raises(CheckpointError, match=r"state.json: its content does not match its state_sha256"):
        load_policy(run_copy)


def test_a_missing_checksum_key_is_an_error(run_copy):
    from mavp.policy.checkpoint import CheckpointError, latest_checkpoint
    from mavp.policy.runtime import load_policy

    ckpt = latest_checkpoint(run_copy)
    state = json.loads((ckpt / "state.json").read_text())
    del state["checksums"]
    (ckpt / "state.json").write_text(json.dumps(state))
    with pytest.raises(CheckpointError, match=r"keys \['checksums'\] are missing"):
        load_policy(run_copy)
    state = json.loads((ckpt / "state.json").read_text())
    del state["state_sha256"]
    (ckpt / "state.json").write_text(json.dumps(state))   # as a run written before checksums
    with pytest.raises(CheckpointError, match="records no checksums.*mavp policy verify .* --stamp"):
        load_policy(run_copy)


def test_an_unlisted_weights_file_is_refused(run_copy):
    """Deleting a file's entry must not switch its check off (EMA weights, say)."""
    from mavp.integrity import json_digest
    from mavp.policy.checkpoint import CheckpointError, latest_checkpoint
    from mavp.policy.runtime import load_policy

    ckpt = latest_checkpoint(run_copy)
    state = json.loads((ckpt / "state.json").read_text())
    del state["checksums"]["model.safetensors"]
    state["state_sha256"] = json_digest(state, "state_sha256")
    (ckpt / "state.json").write_text(json.dumps(state))
    with pytest.raises(CheckpointError, match="model.safetensors: file is not listed"):
        load_policy(run_copy)


def test_an_old_run_is_stamped_on_request_and_then_loads(run_copy, monkeypatch, capsys):
    from mavp.policy.checkpoint import latest_checkpoint
    from mavp.policy.runtime import load_policy

    ckpt = latest_checkpoint(run_copy)
    state = json.loads((ckpt / "state.json").read_text())
    del state["checksums"], state["state_sha256"]
    (ckpt / "state.json").write_text(json.dumps(state))
    code, out, err = run_mavp(monkeypatch, capsys, "policy", "verify", run_copy)
    one_line_error(code, err, "records no checksums", "--stamp")
    code, out, err = run_mavp(monkeypatch, capsys, "policy", "verify", run_copy, "--stamp")
    assert code == 0, err
    assert "checksums recorded" in out and f"{ckpt.name}: ok" in out
    load_policy(run_copy)
    code, out, _ = run_mavp(monkeypatch, capsys, "policy", "verify", run_copy, "--stamp")
    assert code == 0 and "checksums recorded" not in out   # stamping never rewrites recorded ones


# ------------------------------------------------------------------------------ the map's meta.json
@pytest.fixture()
def map_dir(tmp_path):
    """A map folder written by ``write_meta`` (files of the real names; no reconstruction is
    needed to open it)."""
    import numpy as np

    from mavp.mapping.layout import MapLayout
    from mavp.mapping.mapfile import FORMAT, FORMAT_VERSION, write_meta

    layout = MapLayout(tmp_path / "map")
    layout.sparse_dir.mkdir(parents=True)
    for name in ("references.json", "pairs.txt", "sparse/images.bin", "sparse/points3D.bin"):
        (layout.root / name).write_bytes(np.random.default_rng(0).bytes(256))
    write_meta(layout, {"format": FORMAT, "format_version": FORMAT_VERSION,
                        "map_from_colmap": np.eye(4), "quality": {"complete": True, "points": 10}})
    return layout.root


def _edit_meta(map_dir: Path, edit) -> None:
    meta = json.loads((map_dir / "meta.json").read_text())
    edit(meta)
    (map_dir / "meta.json").write_text(json.dumps(meta))


def test_a_shifted_map_transform_is_refused(map_dir, monkeypatch, capsys):
    from mavp.mapping import MapError, load_map

    assert load_map(map_dir).map_from_colmap[0, 3] == 0.0

    def shift(meta):
        meta["map_from_colmap"][0][3] += 0.5
    _edit_meta(map_dir, shift)
    with pytest.raises(MapError, match=r"meta\.json: checksum mismatch of its content"):
        load_map(map_dir)
    code, _, err = run_mavp(monkeypatch, capsys, "map", "verify", map_dir)
    one_line_error(code, err, str(map_dir / "meta.json"), "checksum mismatch")


@pytest.mark.parametrize("edit, expected", [
    (lambda m: m.pop("checksums"), r"key\(s\) \['checksums'\] missing"),
    (lambda m: m.pop("content_sha256"), r"key\(s\) \['content_sha256'\] missing.*mavp map build"),
    (lambda m: m.pop("quality"), "checksum mismatch of its content"),
    (lambda m: m["checksums"].pop("sparse/points3D.bin"), r"points3D\.bin: has no checksum in meta\.json"),
])
def test_a_removed_checksum_or_key_is_an_error_not_a_skip(edit, expected, map_dir):
    from mavp.mapping import MapError, load_map

    _edit_meta(map_dir, edit)
    with pytest.raises(MapError, match=expected):
        load_map(map_dir)


def test_map_verify_lists_what_it_checked(map_dir, monkeypatch, capsys):
    code, out, err = run_mavp(monkeypatch, capsys, "map", "verify", map_dir)
    assert code == 0, err
    assert "meta.json and 4 files: ok" in out
