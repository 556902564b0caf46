"""The tiny bench, made once per session (registered for the whole suite by tests/conftest.py):
``tiny_q5_local`` is (OUT, run_bench's result) of ``mavp bench q5 --profile tiny`` run by the
local executor (its records, relabel, trainings and evaluations in OUT/cache), made once per
run, across pytest-xdist workers too (``tests.helpers.once``), so the result comes back
through JSON. A test that writes into OUT's cache works on a copy."""

from __future__ import annotations

import json

import pytest

from tests.helpers.once import made_once


@pytest.fixture(scope="session")
def tiny_q5_local(tmp_path_factory):
    from mavp.eval.bench import run_bench

    def build(d):
        res = run_bench("q5", d / "out", profile="tiny", executor="local")
        (d / "result.json").write_text(json.dumps(res))

    root = made_once(tmp_path_factory, "bench_local", build)
    return root / "out", json.loads((root / "result.json").read_text())
