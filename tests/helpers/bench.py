"""The tiny bench, made once per session (registered for the whole suite by tests/conftest.py):
``tiny_q5_local`` is (OUT, run_bench's result) of ``mavp bench q5 --profile tiny`` run by the
local executor (its records, relabel, trainings and evaluations in OUT/cache). A test that
writes into OUT works on a copy."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def tiny_q5_local(tmp_path_factory):
    from mavp.eval.bench import run_bench

    out = tmp_path_factory.mktemp("bench_local")
    return out, run_bench("q5", out, profile="tiny", executor="local")
