# Floor-E robot vision pipeline. Every rule is derived from the stage declarations in
# pipeline/stages/ (rules/stages.smk); helpers live in rules/common.smk.
# Build everything:   snakemake --cores all
# Another config:     snakemake --cores all --configfile my.yaml   (builds exactly its scenes)


include: "rules/common.smk"
include: "rules/stages.smk"


rule all:
    input:
        PLAN.targets(),
    default_target: True
