"""A stage that reads every episode never drops an unreadable one silently: it refuses, and
with --skip-unreadable says which it left out (issue 30)."""

from __future__ import annotations

import logging
import shutil

import pytest
from tests.helpers.safety import one_line_error, run_mavp, tiny_run, truncate_episode

from mavp.data import Dataset, DatasetError


@pytest.fixture()
def damaged(synthetic, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(synthetic, data)
    truncate_episode(data, 1)
    assert Dataset(data).unreadable and Dataset(data).episode_indices == [0, 2]
    return data


def test_relabel_refuses_then_skips_with_a_warning(damaged, tmp_path, caplog):
    from mavp.localisation.relabel import relabel_ground_truth

    with pytest.raises(DatasetError, match=r"1 unreadable episode\(s\) \(episode 1: .*--skip-unreadable"):
        relabel_ground_truth(damaged, tmp_path / "a")
    assert not (tmp_path / "a").exists()
    with caplog.at_level(logging.WARNING, logger="mavp"):
        out = relabel_ground_truth(damaged, tmp_path / "b", skip_unreadable=True)
    assert "relabel: skipping 1 unreadable episode(s)" in caplog.text and "episode 1:" in caplog.text
    assert Dataset(out).mavp_meta("derived_from")["episodes"] == [0, 2]


def test_train_refuses_then_skips_with_a_warning(damaged, tmp_path, caplog):
    import json

    with pytest.raises(DatasetError, match="train does not leave them out silently"):
        tiny_run(damaged, tmp_path / "a")
    assert not (tmp_path / "a").exists()
    from tests.helpers.safety import TINY

    from mavp.policy.train import train_policy

    with caplog.at_level(logging.WARNING, logger="mavp"):
        run = train_policy(damaged, tmp_path / "b", variant="velocity", steps=1, skip_unreadable=True,
                           overrides={**TINY, "checkpoint_every": 1})
    assert "train: skipping 1 unreadable episode(s)" in caplog.text
    assert json.loads((run / "config.json").read_text())["episodes"]["train"] == [0, 2]


def test_map_build_refuses_by_default(damaged, tmp_path, monkeypatch, capsys):
    code, _, err = run_mavp(monkeypatch, capsys, "map", "build", damaged, "--out", tmp_path / "map")
    one_line_error(code, err, "map build does not leave them out silently", "episode 1:", "--skip-unreadable")
    assert not (tmp_path / "map").exists()


def test_the_cli_flag_reaches_the_stage(damaged, tmp_path, monkeypatch, capsys, caplog):
    code, out, err = run_mavp(monkeypatch, capsys, "relabel", damaged, "--ground-truth", "--out", tmp_path / "r",
                              "--skip-unreadable")
    assert code == 0, err
    assert "relabel: skipping 1 unreadable episode(s)" in caplog.text  # stderr, outside pytest
    assert Dataset(tmp_path / "r").episode_indices == [0, 1]
