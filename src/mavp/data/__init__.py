"""The episode dataset: LeRobot v3 layout (parquet data, an mp4 per camera; one episode per
file, or several packed to a file as LeRobot does) plus mavp metadata under meta/mavp/.

Recording: `DatasetWriter` (or `stage_episode` in workers, then `DatasetWriter.commit`).
Reading: `Dataset`. Summary: `dataset_info`. Relabelling: `derive_dataset`.
"""

from mavp.data.derive import derive_dataset
from mavp.data.errors import DatasetError, InvalidEpisodeError
from mavp.data.meta import Packing
from mavp.data.reader import Dataset, Episode, readable_episodes
from mavp.data.staging import StagedEpisode, discard_staged, stage_episode
from mavp.data.stats import compute_stats, merge_stats
from mavp.data.summary import dataset_info, format_dataset_info
from mavp.data.video import DEFAULT_VIDEO, HEAD_VIDEO, WRIST_VIDEO, VideoConfig
from mavp.data.writer import DatasetWriter

__all__ = [
    "DEFAULT_VIDEO",
    "HEAD_VIDEO",
    "WRIST_VIDEO",
    "Dataset",
    "DatasetError",
    "DatasetWriter",
    "Episode",
    "InvalidEpisodeError",
    "Packing",
    "StagedEpisode",
    "VideoConfig",
    "compute_stats",
    "dataset_info",
    "derive_dataset",
    "discard_staged",
    "format_dataset_info",
    "merge_stats",
    "readable_episodes",
    "stage_episode",
]
