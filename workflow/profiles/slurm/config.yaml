# Snakemake >= 8 with the Slurm executor plugin (pip install snakemake-executor-plugin-slurm).
# Each shard is one Slurm job; set the partition/account your cluster needs.
executor: slurm
jobs: 100
latency-wait: 60
retries: 1
default-resources:
  slurm_partition: "standard"
  runtime: 240        # minutes per shard
  mem_mb_per_cpu: 2000
set-threads:
  shard: 4
