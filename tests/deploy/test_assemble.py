"""mavp eval and mavp serve build the runtime through one function, with one spelling of each option."""

from __future__ import annotations

import pytest
import torch
from tests.helpers.serve import tiny_run

from mavp.deploy.assemble import RuntimeOptions, assemble, choose_pose_source
from mavp.eval.rollout import EvalConfig
from mavp.policy.variants import get_variant
from mavp.serve.assemble import ServeConfig, build_served_policy

MAP, ODOM, BODY = get_variant("map-pose-aug"), get_variant("odometry-pose"), get_variant("velocity")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield tiny_run(tmp_path_factory.mktemp("deploy") / "run", variant="map-pose")
    torch.set_num_threads(threads)


def test_the_odometry_is_wheel_or_vo_everywhere_and_old_spellings_say_so():
    for make in (lambda o: RuntimeOptions(odometry=o), lambda o: EvalConfig(run="r", task="t", odometry=o),
                 lambda o: ServeConfig(odometry=o)):
        assert make("wheel").odometry == "wheel" and make("vo").odometry == "vo"
        for old in ("sim", "base"):
            with pytest.raises(ValueError, match=f"'wheel'.*'vo'.*'{old}' is now spelled 'wheel'"):
                make(old)
    with pytest.raises(ValueError, match=r"pose_source must be one of \['auto', 'map', 'odometry', 'ground-truth'\]"):
        RuntimeOptions(pose_source="true")


def test_ensemble_newest_is_checked_alike_in_eval_serve_and_the_runtime(run):
    """The parts a runtime takes from the newest chunk: a list or "a,b" becomes a tuple everywhere,
    they need temporal ensembling, and the loaded policy's ensembler takes exactly their dims."""
    for make in (lambda **k: RuntimeOptions(**k), lambda **k: EvalConfig(run="r", task="t", **k),
                 lambda **k: ServeConfig(**k)):
        assert make(temporal_ensemble=True, ensemble_newest="base, gripper").ensemble_newest == ("base", "gripper")
        assert make(temporal_ensemble=True, ensemble_newest=["base"]).ensemble_newest == ("base",)
        with pytest.raises(ValueError, match="needs temporal ensembling"):
            make(ensemble_newest=["base"])
    rt = assemble(run, RuntimeOptions(temporal_ensemble=True, ensemble_newest=("base", "gripper"),
                                      pose_source="ground-truth"))
    assert rt.policy._ensembler.newest_dims == (0, 1, 2, 19, 20)


def test_the_pose_source_follows_the_variant():
    auto, vo = RuntimeOptions(), RuntimeOptions(odometry="vo")
    assert [choose_pose_source(s, auto) for s in (MAP, ODOM, BODY)] == ["map", "odometry", "odometry"]
    assert choose_pose_source(MAP, RuntimeOptions(pose_source="ground-truth")) == "ground-truth"
    assert choose_pose_source(MAP, vo) == "map" and choose_pose_source(ODOM, vo) == "odometry"
    for spec, options in ((ODOM, RuntimeOptions(pose_source="map")), (MAP, RuntimeOptions(pose_source="odometry")),
                          (BODY, vo), (MAP, RuntimeOptions(pose_source="ground-truth", odometry="vo"))):
        with pytest.raises(ValueError, match="pose source|odometry 'vo'"):
            choose_pose_source(spec, options)


def test_eval_names_the_source_of_a_map_frame_pose_only():
    cfg = EvalConfig(run="r", task="t", pose_source="map", odometry="vo", localise_every=5)
    assert cfg.runtime_options("map") == RuntimeOptions(pose_source="map", odometry="vo", localise_every=5)
    assert cfg.runtime_options("odom").pose_source == "auto"  # an odometry-pose variant reads the odometry


def test_eval_and_serve_get_the_same_runtime(run):
    served = build_served_policy(run, ServeConfig(pose_source="ground-truth", control_hz=10.0))
    rt = assemble(run, EvalConfig(run=str(run), task="t").runtime_options("map"))
    assert rt.pose_source == served.metadata["pose_source"] == "ground-truth"
    assert type(rt.source) is type(served.source) and rt.cameras == list(served.spec.cameras)
    assert rt.config(0.1) == served.runtime
    assert rt.replan_every == 10 and assemble(run, RuntimeOptions(temporal_ensemble=True,
                                                                   pose_source="ground-truth")).replan_every == 1
    assert served.source.localisation_counts() is None  # the true pose counts no localisation
