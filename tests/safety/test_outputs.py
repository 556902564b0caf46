"""No command deletes or rewrites files it did not write; every --out is checked before any work
(issue 30: data loss)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from tests.helpers.safety import TINY, one_line_error, run_mavp, tiny_run

UNWRITABLE = Path("/proc/mavp-issue-30/out")  # /proc takes no new files, even from root


def _foreign(folder: Path, *names: str) -> dict[str, bytes]:
    """A folder of someone else's files; returns name -> bytes to compare with later."""
    files = {}
    for name in names or ("notes.txt",):
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(f"not mavp's {name}\n".encode())
        files[name] = path.read_bytes()
    return files


def _untouched(folder: Path, files: dict[str, bytes]) -> None:
    now = {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    assert now == files


# --- the shared helper ---------------------------------------------------------------------

def test_claim_output_dir(tmp_path):
    from mavp.io_safety import OutputError, check_writable, claim_output_dir

    assert claim_output_dir(tmp_path / "new", lambda p: False, "thing") == tmp_path / "new"
    assert not (tmp_path / "new").exists()                          # checks only, makes nothing
    (tmp_path / "empty").mkdir()
    claim_output_dir(tmp_path / "empty", lambda p: False, "thing")
    _foreign(tmp_path / "ours", "marker.json")
    claim_output_dir(tmp_path / "ours", lambda p: (p / "marker.json").exists(), "thing")
    _foreign(tmp_path / "theirs")
    with pytest.raises(OutputError, match=r"theirs: folder is not empty and holds no thing \(marker.json\)"):
        claim_output_dir(tmp_path / "theirs", lambda p: (p / "marker.json").exists(), "thing (marker.json)")
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="file: is a file, not a folder"):
        check_writable(tmp_path / "file")
    with pytest.raises(OutputError, match="cannot be made, .*file is a file"):
        check_writable(tmp_path / "file" / "sub")
    with pytest.raises(OutputError, match="mavp-issue-30/out: cannot write here"):
        check_writable(UNWRITABLE)


# --- map build ------------------------------------------------------------------------------

def test_map_build_refuses_a_folder_of_someone_elses_images_and_sparse(recording, tmp_path, monkeypatch, capsys):
    import mavp.mapping.sampling as sampling

    def must_not_run(*args, **kwargs):
        raise AssertionError("the map build started work in a foreign folder")

    monkeypatch.setattr(sampling, "sample_references", must_not_run)
    out = tmp_path / "theirs"
    files = _foreign(out, "images/left/a.png", "sparse/cameras.bin", "notes.txt")
    code, _, err = run_mavp(monkeypatch, capsys, "map", "build", recording, "--out", out)
    one_line_error(code, err, str(out), "holds no map")
    _untouched(out, files)


def test_map_build_still_resumes_its_own_folder(tmp_path):
    from mavp.mapping.pipeline import is_map_folder

    (tmp_path / "stages").mkdir()
    (tmp_path / "stages" / "sampling.json").write_text("{}")     # a build killed in its first stage
    assert is_map_folder(tmp_path)
    (tmp_path / "stages" / "sampling.json").unlink()
    (tmp_path / "meta.json").write_text(json.dumps({"format": "mavp-map"}))
    assert is_map_folder(tmp_path)
    (tmp_path / "meta.json").write_text(json.dumps({"format": "something-else"}))
    assert not is_map_folder(tmp_path)


# --- train ----------------------------------------------------------------------------------

def test_train_refuses_a_foreign_folder_and_resumes_its_own(synthetic, tmp_path):
    out = tmp_path / "theirs"
    files = _foreign(out, "stats.json", "metrics.jsonl")
    with pytest.raises(ValueError, match="theirs: folder is not empty and holds no training run"):
        tiny_run(synthetic, out)
    _untouched(out, files)
    ours = tiny_run(synthetic, tmp_path / "ours", steps=2)
    tiny_run(synthetic, ours, steps=3)                               # extends its own run
    rows = [json.loads(ln) for ln in (ours / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["step"] == 3


def test_a_run_that_never_checkpointed_starts_over(synthetic, tmp_path):
    """A start that failed (bad overrides, a crash before the first checkpoint) leaves a
    config.json; the corrected rerun takes its place instead of refusing it."""
    from mavp.policy.train import train_policy

    out = tmp_path / "run"
    run = tiny_run(synthetic, out)
    shutil.rmtree(run / "checkpoints")
    train_policy(synthetic, out, variant="velocity", steps=2, seed=7,
                 overrides={**TINY, "checkpoint_every": 2, "lr": 1e-3})
    assert json.loads((out / "config.json").read_text())["seed"] == 7


# --- relabel, eval, map show, map evaluate, bench: refused before any work --------------------

def test_relabel_refuses_a_non_empty_folder_before_it_localises(recording, tmp_path):
    from mavp.localisation.relabel import relabel_ground_truth, relabel_with_map

    out = tmp_path / "theirs"
    files = _foreign(out)
    with pytest.raises(ValueError, match="theirs: folder is not empty; relabelling writes a new dataset"):
        relabel_with_map(recording, tmp_path / "no-map-here", out)        # before the map is even opened
    with pytest.raises(ValueError, match="theirs: folder is not empty; relabelling"):
        relabel_ground_truth(recording, out)
    _untouched(out, files)


def test_eval_refuses_a_foreign_out_before_any_rollout(run, tmp_path, monkeypatch, capsys):
    import mavp.policy.runtime as runtime

    def must_not_load(*args, **kwargs):
        raise AssertionError("eval loaded the policy before checking --out")

    monkeypatch.setattr(runtime, "load_policy", must_not_load)
    out = tmp_path / "theirs"
    files = _foreign(out)
    code, _, err = run_mavp(monkeypatch, capsys, "eval", run, "--rollouts", "1", "--out", out)
    one_line_error(code, err, str(out), "holds no evaluation")
    _untouched(out, files)


def test_map_show_and_map_evaluate_refuse_a_foreign_out(tmp_path, monkeypatch, capsys):
    out = tmp_path / "theirs"
    files = _foreign(out)
    code, _, err = run_mavp(monkeypatch, capsys, "map", "show", tmp_path / "no-map", "--out", out)
    one_line_error(code, err, str(out), "holds no map pictures")
    code, _, err = run_mavp(monkeypatch, capsys, "map", "evaluate", tmp_path / "no-map", tmp_path / "no-data",
                            "--out", out)
    one_line_error(code, err, str(out), "holds no map evaluation")
    _untouched(out, files)


def test_bench_refuses_a_foreign_out_before_any_unit(tmp_path, monkeypatch, capsys):
    import mavp.eval.bench as bench
    import mavp.eval.gate as gate

    def must_not_run(*args, **kwargs):
        raise AssertionError("the bench started work in a foreign folder")

    monkeypatch.setattr(bench, "run_local", must_not_run)
    monkeypatch.setattr(gate, "run_local", must_not_run)
    out = tmp_path / "theirs"
    files = _foreign(out)
    code, _, err = run_mavp(monkeypatch, capsys, "bench", "q5", "--profile", "tiny", "--out", out)
    one_line_error(code, err, str(out), "holds no bench output")
    code, _, err = run_mavp(monkeypatch, capsys, "bench", "gate", "--profile", "tiny", "--out", out)
    one_line_error(code, err, str(out), "holds no mavp.bench/gate/1 output")
    _untouched(out, files)
    (out / "cache").mkdir()                                          # an interrupted bench: its own
    assert bench.is_bench_folder(out)


# --- every writing command: an unwritable --out is one line, before any work -----------------

@pytest.mark.parametrize("args", [
    ["sim", "record", "--episodes", "1", "--out", "{out}"],
    ["map", "build", "{data}", "--out", "{out}"],
    ["relabel", "{data}", "--ground-truth", "--out", "{out}"],
    ["train", "{data}", "--variant", "velocity", "--out", "{out}"],
    ["eval", "{run}", "--rollouts", "1", "--out", "{out}"],
    ["map", "evaluate", "{map}", "{data}", "--out", "{out}"],
    ["map", "show", "{map}", "--out", "{out}"],
    ["bench", "q5", "--profile", "tiny", "--out", "{out}"],
    ["dataset", "import", "{data}", "--config", "{robot}", "--out", "{out}"],
    ["calib", "check", "{data}", "--out", "{out}"],
    ["sim", "render", "--out", "{out}/demo.png"],
], ids=lambda a: " ".join(a[:2]).replace(" {data}", "").replace(" {run}", "").replace(" {map}", ""))
@pytest.mark.parametrize("where", ["proc", "under-a-file"])
def test_an_unwritable_out_is_one_line_before_any_work(args, where, synthetic, tmp_path, monkeypatch, capsys):
    import mavp.sim.record as record

    def must_not_run(*a, **k):
        raise AssertionError("work started before --out was checked")

    monkeypatch.setattr(record, "SimEnv", must_not_run, raising=False)
    monkeypatch.setattr("mavp.sim.env.SimEnv", must_not_run)
    (tmp_path / "a-file").write_text("x")
    out = UNWRITABLE if where == "proc" else tmp_path / "a-file" / "out"
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"schema": "mavp.train_config/1", "map": None}))
    fill = {"out": str(out), "data": str(synthetic), "run": str(run), "map": str(tmp_path / "no-map"),
            "robot": str(Path(__file__).resolve().parents[2] / "examples" / "robot" / "robot.yaml")}
    code, _, err = run_mavp(monkeypatch, capsys, *[a.format(**fill) for a in args])
    one_line_error(code, err, str(out))
