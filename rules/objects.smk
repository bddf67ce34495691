# Seed 000 §3: non-planar objects by differencing homography-warped views, and the world map.


def objects_report(path):
    return report(path, caption="../report/objects.rst", category="{scene}", subcategory="000 §3 objects")


rule objects:
    input:
        scene=scene_files(*layout.STAGE_INPUTS["objects"]),
        truth=truth_files,
        masks=mask_files,
        code=code("geometry.py", "warp.py", "correspondences.py", "detection.py", "draw.py", "stages/_inputs.py", "stages/objects.py"),
    output:
        warps=[objects_report(f"results/{{scene}}/deliverables/{f}") for f in ("floor6_to_7.jpg", "floor7_to_6.jpg")],
        diff=objects_report("results/{scene}/deliverables/diffImage.jpg"),
        binary=objects_report("results/{scene}/deliverables/binaryDiffImage.jpg"),
        worldmap=objects_report("results/{scene}/deliverables/worldmap.jpg"),
        mat="results/{scene}/deliverables/sec3_3.mat",
        labels="results/{scene}/work/floor6_blobs.png",
        metrics="results/{scene}/metrics/objects.json",
        rrd="results/{scene}/recordings/objects.rrd",
    params:
        cfg=P["objects"],
        corr=P["correspondences"],
        scene_dir=scene_dir_param,
        truth=truth_arg,
        masks=mask_arg,
    wildcard_constraints:
        scene=one_of(FLOORE),
    log:
        "logs/{scene}/objects.log",
    resources:
        mem_mb=600,
    shell:
        "{PY:q} -m pipeline.stages.objects --scene {wildcards.scene} --params {params.cfg:q}"
        " --correspondences {params.corr:q} --scene-dir {params.scene_dir:q} {params.truth} {params.masks}"
        " --out-dir results/{wildcards.scene}/deliverables --out-labels {output.labels} --out-metrics {output.metrics} --recording {output.rrd} 2> {log}"
