# Seed 000 §4: checkerboard calibration, extrinsics from check_ext.jpg, the hummingbird.


rule calibration:
    input:
        images=calibration_images,
        ext=scene_files(layout.CHECK_EXT),
        labels="results/{scene}/work/floor6_blobs.png",
        sec3="results/{scene}/deliverables/sec3_3.mat",
        truth=calibration_truth,
        truth_floore=truth_files,
        masks=mask_files,
        code=code("calibration.py", "camera.py", "geometry.py", "stages/calibration.py"),
    output:
        k="results/{scene}/deliverables/sec4_1.mat",
        ext="results/{scene}/deliverables/sec4_2.mat",
        pt="results/{scene}/deliverables/sec4_3.mat",
        metrics="results/{scene}/metrics/calibration.json",
        rrd="results/{scene}/recordings/calibration.rrd",
    params:
        cfg=P["calibration"],
        scene_dir=scene_dir_param,
        truth=calibration_truth_args,
    wildcard_constraints:
        scene=one_of(FLOORE),
    log:
        "logs/{scene}/calibration.log",
    resources:
        mem_mb=600,
    shell:
        "{PY:q} -m pipeline.stages.calibration --scene {wildcards.scene} --params {params.cfg:q}"
        " --scene-dir {params.scene_dir:q} {params.truth} --ext {input.ext:q} --objects-labels {input.labels}"
        " --sec3 {input.sec3} --out-k {output.k} --out-ext {output.ext} --out-pt {output.pt}"
        " --out-metrics {output.metrics} --recording {output.rrd} 2> {log}"


rule calibration_only:
    input:
        images=calibration_images,
        code=code("calibration.py", "camera.py", "geometry.py", "stages/calibration.py"),
    output:
        k="results/{scene}/deliverables/sec4_1.mat",
        metrics="results/{scene}/metrics/calibration.json",
        rrd="results/{scene}/recordings/calibration.rrd",
    params:
        cfg=P["calibration"],
        scene_dir=scene_dir_param,
    wildcard_constraints:
        scene=one_of(CALIBRATION_ONLY),
    log:
        "logs/{scene}/calibration.log",
    resources:
        mem_mb=600,
    shell:
        "{PY:q} -m pipeline.stages.calibration --scene {wildcards.scene} --params {params.cfg:q}"
        " --scene-dir {params.scene_dir:q} --out-k {output.k} --out-metrics {output.metrics} --recording {output.rrd} 2> {log}"
