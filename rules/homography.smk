# Seed 000 §2.2-2.3.1: correspondences, the floor2 -> floor3 homography, the warps of floor1,
# and the overhead view of floor2.


rule correspondences:
    input:
        scene=scene_files(*layout.STAGE_INPUTS["correspondences"]),
        code=code("geometry.py", "correspondences.py", "stages/_inputs.py", "stages/correspondences.py"),
    output:
        points="results/{scene}/work/correspondences.json",
        metrics="results/{scene}/metrics/correspondences.json",
        rrd="results/{scene}/recordings/correspondences.rrd",
    params:
        cfg=P["correspondences"],
        scene_dir=scene_dir_param,
    wildcard_constraints:
        scene=one_of(FLOORE),
    log:
        "logs/{scene}/correspondences.log",
    resources:
        mem_mb=300,
    shell:
        "{PY:q} -m pipeline.stages.correspondences --scene {wildcards.scene} --params {params.cfg:q}"
        " --scene-dir {params.scene_dir:q} --out-points {output.points} --out-metrics {output.metrics}"
        " --recording {output.rrd} 2> {log}"


rule homography:
    input:
        scene=scene_files(*layout.STAGE_INPUTS["homography"]),
        points="results/{scene}/work/correspondences.json",
        truth=truth_files,
        code=code("geometry.py", "warp.py", "metrics.py", "camera.py", "stages/homography.py"),
    output:
        mat="results/{scene}/deliverables/sec2_3.mat",
        warp=report("results/{scene}/deliverables/floor_2_to_3.jpg", caption="../report/homography.rst", category="{scene}", subcategory="000 §2.3 homography"),
        metrics="results/{scene}/metrics/homography.json",
        rrd="results/{scene}/recordings/homography.rrd",
    params:
        cfg=P["homography"],
        scene_dir=scene_dir_param,
        truth=truth_arg,
    log:
        "logs/{scene}/homography.log",
    resources:
        mem_mb=500,
    shell:
        "{PY:q} -m pipeline.stages.homography --scene {wildcards.scene} --params {params.cfg:q}"
        " --scene-dir {params.scene_dir:q} --points {input.points} {params.truth}"
        " --out-mat {output.mat} --out-warp {output.warp} --out-metrics {output.metrics}"
        " --recording {output.rrd} 2> {log}"


rule warps:
    input:
        scene=scene_files(*layout.STAGE_INPUTS["warps"]),
        code=code("geometry.py", "warp.py", "stages/warps.py"),
    output:
        h1=report("results/{scene}/deliverables/floor1_h1.jpg", caption="../report/warps.rst", category="{scene}", subcategory="000 §2.2 warps"),
        h2=report("results/{scene}/deliverables/floor1_h2.jpg", caption="../report/warps.rst", category="{scene}", subcategory="000 §2.2 warps"),
        h3=report("results/{scene}/deliverables/floor1_h3.jpg", caption="../report/warps.rst", category="{scene}", subcategory="000 §2.2 warps"),
        metrics="results/{scene}/metrics/warps.json",
        rrd="results/{scene}/recordings/warps.rrd",
    params:
        cfg=P["warps"],
        scene_dir=scene_dir_param,
    log:
        "logs/{scene}/warps.log",
    resources:
        mem_mb=600,
    shell:
        "{PY:q} -m pipeline.stages.warps --scene {wildcards.scene} --params {params.cfg:q}"
        " --scene-dir {params.scene_dir:q} --out-h1 {output.h1} --out-h2 {output.h2} --out-h3 {output.h3}"
        " --out-metrics {output.metrics} --recording {output.rrd} 2> {log}"


rule overhead:
    input:
        scene=scene_files(*layout.STAGE_INPUTS["overhead"]),
        points="results/{scene}/work/correspondences.json",
        truth=truth_files,
        code=code("geometry.py", "warp.py", "metrics.py", "camera.py", "overhead.py", "stages/overhead.py"),
    output:
        top=report("results/{scene}/deliverables/floor2_to_top.jpg", caption="../report/overhead.rst", category="{scene}", subcategory="000 §2.3.1 overhead"),
        metrics="results/{scene}/metrics/overhead.json",
        rrd="results/{scene}/recordings/overhead.rrd",
    params:
        cfg=P["overhead"],
        scene_dir=scene_dir_param,
        truth=truth_arg,
        tile=tile_size_param,
    log:
        "logs/{scene}/overhead.log",
    resources:
        mem_mb=500,
    shell:
        "{PY:q} -m pipeline.stages.overhead --scene {wildcards.scene} --params {params.cfg:q}"
        " --scene-dir {params.scene_dir:q} --points {input.points} --tile-size-m {params.tile} {params.truth}"
        " --out-top {output.top} --out-metrics {output.metrics} --recording {output.rrd} 2> {log}"
