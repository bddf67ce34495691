# Running the pipeline on a SLURM cluster through Snakemake's executor plugin:
#   python -m pip install -e ".[slurm]"
#   snakemake --profile profiles/slurm
# Each rule declares its memory (resources: mem_mb) and runs single-threaded; every job is one
# SLURM job. Set your partition and account below (or with --default-resources on the command line).
executor: slurm
jobs: 50
latency-wait: 60
rerun-incomplete: true
default-resources:
  runtime: 30          # minutes; the longest stage (rendering) takes well under one
  mem_mb: 1000
  # slurm_partition: "compute"
  # slurm_account: "my_account"
