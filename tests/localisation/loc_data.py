"""Settings shared by the localisation tests (imported by name, like tests/mapping/mapping_data.py)."""

from __future__ import annotations

import os
from pathlib import Path

from mavp.mapping import MapConfig

# A recorded dataset to reuse (read only; at least 2 episodes of TASK), or None: record one.
GATE = Path(os.environ["MAVP_LOCALISATION_TEST_DATA"]) if os.environ.get("MAVP_LOCALISATION_TEST_DATA") else None
TASK = "disassemble_and_deliver"
EPISODES = 2
MAP_EPISODES = (0,)   # the map; episode 1 is held out for queries, VO and relabelling
QUERY_EPISODE = 1


def small_config(**kw) -> MapConfig:
    """One demonstration x 8 stereo pairs (plus densification), one COLMAP thread."""
    base = dict(episodes=MAP_EPISODES, pairs_per_episode=8, num_threads=1, retrieval_top_k=4,
                verify_max_trials=1000)
    base.update(kw)
    return MapConfig(**base)
