# Local runs: as many shards at once as --cores allows.
cores: 2
latency-wait: 5
