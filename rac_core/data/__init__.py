"""Recorded episodes: validation, HDF5 shards, training datasets and the collection runner.

See docs/data.md for the episode fields, the shard layout and how collection and splits work.
"""

from rac_core.data.collect import (
    CollectError,
    CollectionInterrupted,
    CollectResult,
    collect,
    episode_seed,
    shard_name,
)
from rac_core.data.dataset import SequenceDataset, in_validation
from rac_core.data.info import DatasetInfo, dataset_info, fingerprint
from rac_core.data.mixing import MixedDataset, MixtureSampler
from rac_core.data.schema import ACTION_DIM, STATE_DIM, Episode
from rac_core.data.shards import (
    SCHEMA_VERSION,
    ImageSizeError,
    SchemaVersionError,
    Shard,
    ShardError,
    ShardInfo,
    ShardWriter,
    find_shards,
    open_shard,
    read_episode,
    read_shard_info,
    read_shard_infos,
    verify_shard,
)
from rac_core.data.synthetic import SyntheticEpisodes

__all__ = [
    "ACTION_DIM",
    "SCHEMA_VERSION",
    "STATE_DIM",
    "CollectError",
    "CollectionInterrupted",
    "CollectResult",
    "DatasetInfo",
    "Episode",
    "ImageSizeError",
    "MixedDataset",
    "MixtureSampler",
    "SchemaVersionError",
    "SequenceDataset",
    "Shard",
    "ShardError",
    "ShardInfo",
    "ShardWriter",
    "SyntheticEpisodes",
    "collect",
    "dataset_info",
    "episode_seed",
    "find_shards",
    "fingerprint",
    "in_validation",
    "open_shard",
    "read_episode",
    "read_shard_info",
    "read_shard_infos",
    "shard_name",
    "verify_shard",
]
