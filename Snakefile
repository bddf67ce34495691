# Floor-E robot vision pipeline. Rules live in rules/*.smk, helpers in rules/common.smk.
# Build everything:   snakemake --cores all
# Another config:     snakemake --cores all --configfile my.yaml   (builds exactly its scenes)

include: "rules/common.smk"
include: "rules/scene.smk"
include: "rules/homography.smk"
include: "rules/mosaic.smk"
include: "rules/objects.smk"
include: "rules/calibration.smk"
include: "rules/worksheet.smk"
include: "rules/report.smk"


rule all:
    input:
        all_targets(),
    default_target: True
