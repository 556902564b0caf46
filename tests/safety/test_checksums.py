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


def test_a_deleted_listed_weights_file_is_an_error_not_a_fallback(run_copy):
    """A checkpoint whose state.json lists EMA weights never falls back to the raw ones."""
    from mavp.integrity import json_digest
    from mavp.policy.checkpoint import CheckpointError, latest_checkpoint
    from mavp.policy.runtime import load_policy

    ckpt = latest_checkpoint(run_copy)
    state = json.loads((ckpt / "state.json").read_text())
    state["checksums"]["ema.safetensors"] = state["checksums"]["model.safetensors"]
    state["state_sha256"] = json_digest(state, "state_sha256")
    (ckpt / "state.json").write_text(json.dumps(state))
    with pytest.raises(CheckpointError, match="ema.safetensors: file is missing"):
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
    (lambda m: m.pop("content_sha256"), r"key\(s\) \['content_sha256'\] missing.*map verify .* --stamp"),
    (lambda m: m.pop("quality"), "checksum mismatch of its content"),
    (lambda m: m["checksums"].pop("sparse/points3D.bin"), r"points3D\.bin: has no checksum in meta\.json"),
])
def test_a_removed_checksum_or_key_is_an_error_not_a_skip(edit, expected, map_dir):
    from mavp.mapping import MapError, load_map

    _edit_meta(map_dir, edit)
    with pytest.raises(MapError, match=expected):
        load_map(map_dir)


def test_map_verify_lists_what_it_checked_and_stamps_an_old_map(map_dir, monkeypatch, capsys):
    from mavp.mapping import load_map

    code, out, err = run_mavp(monkeypatch, capsys, "map", "verify", map_dir)
    assert code == 0, err
    assert "meta.json and 4 files: ok" in out
    _edit_meta(map_dir, lambda m: m.pop("content_sha256"))            # as a map built before it
    code, out, err = run_mavp(monkeypatch, capsys, "map", "verify", map_dir)
    one_line_error(code, err, "content_sha256", "--stamp")
    code, out, err = run_mavp(monkeypatch, capsys, "map", "verify", map_dir, "--stamp")
    assert code == 0 and "content_sha256 recorded" in out, err
    load_map(map_dir)
    flip(map_dir / "pairs.txt", 8)                                     # stamping never trusts a bad file
    _edit_meta(map_dir, lambda m: m.pop("content_sha256"))
    code, _, err = run_mavp(monkeypatch, capsys, "map", "verify", map_dir, "--stamp")
    one_line_error(code, err, "pairs.txt: checksum mismatch")
    assert "content_sha256" not in json.loads((map_dir / "meta.json").read_text())


# ------------------------------------------------------------------------------ datasets
@pytest.fixture()
def data(synthetic, tmp_path):
    copy = tmp_path / "data"
    shutil.copytree(synthetic, copy)
    return copy


def test_flipped_bytes_in_a_data_parquet_are_refused_by_every_reader(data, tmp_path, monkeypatch, capsys):
    from tests.helpers.safety import tiny_run

    from mavp.data import Dataset, DatasetError

    path = Dataset(data).file_path(1, "data")
    size = path.stat().st_size
    flip(path, 64, at=size // 2)
    assert path.stat().st_size == size
    dataset = Dataset(data)
    assert dataset.episode_indices == [0, 2] and "checksum mismatch" in dataset.unreadable[1]
    with pytest.raises(DatasetError, match="checksum mismatch"):
        dataset.episode(1)
    with pytest.raises(DatasetError, match=f"episode 1: {path}: checksum mismatch"):
        tiny_run(data, tmp_path / "run")                                     # train
    for args in (("map", "build", data, "--out", tmp_path / "map"),
                 ("relabel", data, "--ground-truth", "--out", tmp_path / "rel")):
        code, _, err = run_mavp(monkeypatch, capsys, *args)
        one_line_error(code, err, str(path), "checksum mismatch")
    code, out, err = run_mavp(monkeypatch, capsys, "dataset", "verify", data)
    one_line_error(code, err, "1 of 3 episode(s)", str(path))
    assert "episode 0: ok" in out and f"episode 1: FAILED {path}: checksum mismatch" in out
    info = json.loads(run_mavp(monkeypatch, capsys, "dataset", "info", data, "--json")[1])
    assert info["episodes"] == 2 and "checksum mismatch" in info["incomplete"][0]["reason"]


def test_flipped_bytes_in_an_mp4_are_refused(data, tmp_path):
    from mavp.data import Dataset, DatasetError
    from mavp.localisation.relabel import relabel_ground_truth

    path = Dataset(data).file_path(2, "head_left")
    flip(path, 64, at=path.stat().st_size // 2)
    dataset = Dataset(data)
    assert dataset.episode_indices == [0, 1]
    with pytest.raises(DatasetError, match=f"{path}: checksum mismatch"):
        dataset.images(2, "head_left")
    with pytest.raises(DatasetError, match=f"{path}: checksum mismatch"):
        relabel_ground_truth(data, tmp_path / "rel")


def test_an_edited_meta_file_is_refused_naming_it(data):
    from mavp.data import Dataset, DatasetError

    calib = data / "meta" / "mavp" / "calibration.json"
    calib.write_text(json.dumps({"cameras": {"head_left": {}}}))
    with pytest.raises(DatasetError, match=f"{calib}: checksum mismatch"):
        Dataset(data)
    (data / "meta" / "mavp" / "extra.json").write_text("{}")
    calib.unlink()
    with pytest.raises(DatasetError, match="calibration.json: file is missing"):
        Dataset(data)


def test_a_removed_dataset_checksum_is_an_error_not_a_skip(data, monkeypatch, capsys):
    from mavp.data import Dataset, DatasetError
    from mavp.data.checksums import CHECKSUMS_PATH

    sums_path = data / CHECKSUMS_PATH
    sums = json.loads(sums_path.read_text())
    rel = Dataset(data).file_path(0, "wrist_left").relative_to(data).as_posix()
    del sums["files"][rel]
    sums_path.write_text(json.dumps(sums))
    assert "has no checksum" in Dataset(data).unreadable[0]
    sums_path.unlink()                                     # as a dataset written before checksums
    with pytest.raises(DatasetError, match="records no checksums.*mavp dataset verify .* --stamp"):
        Dataset(data)
    code, _, err = run_mavp(monkeypatch, capsys, "dataset", "info", data)
    one_line_error(code, err, str(sums_path), "--stamp")
    code, out, err = run_mavp(monkeypatch, capsys, "dataset", "verify", data, "--stamp")
    assert code == 0, err
    assert "checksums recorded" in out and out.count(": ok (") == 3 and "meta/: ok" in out
    assert Dataset(data).episode_indices == [0, 1, 2]


def test_writer_records_every_file_and_a_derived_dataset_keeps_them(synthetic, tmp_path):
    from mavp.data import Dataset
    from mavp.data.checksums import DatasetChecksums, meta_files
    from mavp.integrity import sha256_file
    from mavp.localisation.relabel import relabel_ground_truth

    for root in (synthetic, relabel_ground_truth(synthetic, tmp_path / "rel")):
        sums = DatasetChecksums.load(root)
        ds = Dataset(root)
        episode_files = {rel for rels in ds.episode_relpaths().values() for rel in rels}
        assert set(sums.files) == episode_files and len(episode_files) == 3 * 6
        assert set(sums.meta) == set(meta_files(root)) and "meta/info.json" in sums.meta
        assert sums.meta_episodes == 3
        assert all(sha256_file(root / rel) == d for rel, d in {**sums.files, **sums.meta}.items())
