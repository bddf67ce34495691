# Seed 000 §2.4: the two-image mosaic (pittsburgh_panorama.jpg).


rule mosaic:
    input:
        scene=mosaic_inputs,
        truth=mosaic_truth,
        code=code("geometry.py", "warp.py", "mosaic.py", "metrics.py", "correspondences.py", "render/texture.py", "stages/_inputs.py", "stages/mosaic.py"),
    output:
        panorama=report("results/{scene}/deliverables/pittsburgh_panorama.jpg", caption="../report/mosaic.rst", category="{scene}", subcategory="000 §2.4 mosaic"),
        metrics="results/{scene}/metrics/mosaic.json",
        rrd="results/{scene}/recordings/mosaic.rrd",
    params:
        cfg=P["mosaic"],
        scene_dir=scene_dir_param,
        truth=mosaic_truth_args,
    wildcard_constraints:
        scene=one_of(MOSAIC),
    log:
        "logs/{scene}/mosaic.log",
    resources:
        mem_mb=1000,
    shell:
        "{PY:q} -m pipeline.stages.mosaic --scene {wildcards.scene} --params {params.cfg:q}"
        " --scene-dir {params.scene_dir:q} {params.truth} --out-panorama {output.panorama}"
        " --out-metrics {output.metrics} --recording {output.rrd} 2> {log}"
