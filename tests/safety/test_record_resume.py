"""``mavp sim record``: --resume continues only the same recording; --episodes must be >= 1
(issue 30)."""

from __future__ import annotations

import shutil

import pytest
from tests.helpers.safety import one_line_error, run_mavp

from mavp.data import Dataset


def _state(root):
    return (root / "meta" / "mavp" / "sim.json").read_bytes(), Dataset(root).episode_indices


@pytest.mark.parametrize("change, field", [
    (["--task", "bag_packing"], "task"),
    (["--seed", "5"], "seed"),
    (["--no-base-error"], "params_hash"),
])
def test_resume_refuses_another_task_seed_or_simulator(change, field, recording, tmp_path, monkeypatch, capsys):
    data = tmp_path / "data"
    shutil.copytree(recording, data)
    before = _state(data)
    code, _, err = run_mavp(monkeypatch, capsys, "sim", "record", "--out", data, "--episodes", "2", "--resume",
                            "--workers", "1", *change)
    one_line_error(code, err, str(data), f"cannot resume, the recording has {field}", "meta/mavp/sim.json")
    assert _state(data) == before                      # nothing appended, provenance kept


def test_resume_refuses_a_recording_of_another_task_revision(recording, tmp_path, monkeypatch, capsys):
    """A task whose demonstration changed (``Task.revision``) does not continue its old demos."""
    import json

    data = tmp_path / "data"
    shutil.copytree(recording, data)
    sim = data / "meta" / "mavp" / "sim.json"
    doc = json.loads(sim.read_text())
    assert doc["task_revision"] == 0
    sim.write_text(json.dumps(doc | {"task_revision": 7}))

    def files():
        return sorted((str(p.relative_to(data)), p.read_bytes()) for p in data.rglob("*") if p.is_file())

    before = files()
    code, _, err = run_mavp(monkeypatch, capsys, "sim", "record", "--out", data, "--episodes", "2", "--resume",
                            "--workers", "1")
    one_line_error(code, err, str(data), "cannot resume, the recording has task_revision 7", "meta/mavp/sim.json")
    assert files() == before


def test_resume_refuses_a_dataset_it_did_not_record(tmp_path, monkeypatch, capsys):
    data = tmp_path / "lerobot"
    (data / "meta").mkdir(parents=True)
    (data / "meta" / "info.json").write_text('{"codebase_version": "v3.0"}')   # not a mavp dataset
    code, _, err = run_mavp(monkeypatch, capsys, "sim", "record", "--out", data, "--episodes", "1", "--resume")
    one_line_error(code, err, str(data), "holds no mavp dataset")
    assert sorted(p.name for p in data.rglob("*")) == ["info.json", "meta"]


def test_the_hint_names_the_option_and_a_matching_resume_continues(recording, tmp_path, monkeypatch, capsys):
    data = tmp_path / "data"
    shutil.copytree(recording, data)
    code, _, err = run_mavp(monkeypatch, capsys, "sim", "record", "--out", data, "--episodes", "2")
    one_line_error(code, err, str(data), "--resume")
    assert "append=True" not in err
    code, out, err = run_mavp(monkeypatch, capsys, "sim", "record", "--out", data, "--episodes", "2", "--resume",
                              "--workers", "1")
    assert code == 0, err
    assert Dataset(data).episode_indices == [0, 1]


@pytest.mark.parametrize("episodes", ["0", "-1"])
def test_episodes_must_be_at_least_one(episodes, tmp_path, monkeypatch, capsys):
    code, _, err = run_mavp(monkeypatch, capsys, "sim", "record", "--out", tmp_path / "d", "--episodes", episodes)
    one_line_error(code, err, "--episodes must be >= 1")
    assert not (tmp_path / "d").exists()
    from mavp.sim.record import record_dataset

    with pytest.raises(ValueError, match="episodes must be an integer >= 1"):
        record_dataset("disassemble_and_deliver", int(episodes), tmp_path / "d", progress=False)
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("value", ["0", "100,-1", "big", "1,2,3"])
def test_a_bad_pack_mb_is_one_line_before_any_work(value, tmp_path, monkeypatch, capsys):
    code, _, err = run_mavp(monkeypatch, capsys, "sim", "record", "--out", tmp_path / "d", "--episodes", "1",
                            "--pack-mb", value)
    one_line_error(code, err, "--pack-mb", repr(value))
    assert not (tmp_path / "d").exists()
