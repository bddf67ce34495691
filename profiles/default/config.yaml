# Defaults Snakemake applies to every run of this workflow (a workflow profile).
# A run that was killed leaves its running jobs marked incomplete; the next run redoes them.
rerun-incomplete: true
printshellcmds: false
# Snakemake's greedy job selection, not its ILP one: with 2 cores and no temporary files the ILP
# has nothing more to gain, and its solver (a CBC process each time jobs are selected) sometimes
# ran into its 10 s limit before the first jobs of a folder scene started
# (benchmarks/README.md). The greedy one starts the ready jobs by their priority first.
scheduler: greedy
