"""Settings shared by the mapping tests."""

from __future__ import annotations

import os
from pathlib import Path

from mavp.mapping import MapConfig

# A recorded dataset to reuse (read only), or None: the tests then record their own.
GATE = Path(os.environ["MAVP_MAPPING_TEST_DATA"]) if os.environ.get("MAVP_MAPPING_TEST_DATA") else None
TASK = "disassemble_and_deliver"
EPISODES = (0, 1)
PAIRS = 6


def small_config(**kw) -> MapConfig:
    """2 demonstrations x 6 stereo pairs, one COLMAP thread, short RANSAC."""
    base = dict(episodes=EPISODES, pairs_per_episode=PAIRS, num_threads=1,
                retrieval_top_k=4, verify_max_trials=1000)
    base.update(kw)
    return MapConfig(**base)
