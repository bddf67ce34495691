# Defaults Snakemake applies to every run of this workflow (a workflow profile).
# A run that was killed leaves its running jobs marked incomplete; the next run redoes them.
rerun-incomplete: true
printshellcmds: false
