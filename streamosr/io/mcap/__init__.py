"""MCAP files: reading (damage-tolerant), the raw records, the source and the sink."""
