"""VO training data: `python -m sims.collect` drives the shortest-path expert with noisy actuation
and writes HDF5 shards in the format of `vo_model.schema`. Imports `sims.world` and `sims.nav`."""

from sims.data.collection import CollectionMismatch, CollectParams, collect, shard_name, write_shard

__all__ = ["CollectParams", "CollectionMismatch", "collect", "shard_name", "write_shard"]
