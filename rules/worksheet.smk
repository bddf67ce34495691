# Seed 001: worksheet photograph -> sheet coordinates -> inverse kinematics of the two-link arm.


rule worksheet:
    input:
        scene=scene_files(layout.SHEET),
        truth=truth_files,
        code=code("geometry.py", "worksheet.py", "kinematics.py", "draw.py", "seed001.py", "render/texture.py", "stages/worksheet.py"),
    output:
        homography="results/{scene}/deliverables/sheet_homography.txt",
        shapes="results/{scene}/deliverables/shapes.csv",
        angles="results/{scene}/deliverables/joint_angles.csv",
        comparison="results/{scene}/deliverables/paper_comparison.md",
        arms=[report(f"results/{{scene}}/deliverables/arm_{t}.png", caption="../report/worksheet.rst", category="{scene}", subcategory="001 worksheet and IK") for t in TARGET_NAMES],
        metrics="results/{scene}/metrics/worksheet.json",
        rrd="results/{scene}/recordings/worksheet.rrd",
    params:
        cfg=P["worksheet"],
        arm=P["arm"],
        scene_dir=scene_dir_param,
        truth=truth_arg,
        targets=",".join(TARGET_NAMES),
    wildcard_constraints:
        scene=one_of(WORKSHEET),
    log:
        "logs/{scene}/worksheet.log",
    resources:
        mem_mb=600,
    shell:
        "{PY:q} -m pipeline.stages.worksheet --scene {wildcards.scene} --params {params.cfg:q} --arm {params.arm:q}"
        " --scene-dir {params.scene_dir:q} {params.truth} --out-dir results/{wildcards.scene}/deliverables"
        " --targets {params.targets:q} --out-metrics {output.metrics} --recording {output.rrd} 2> {log}"


rule control:
    input:
        worksheet="results/{scene}/metrics/worksheet.json",
        code=code("dynamics.py", "pd_control.py", "kinematics.py", "plots.py", "stages/control.py"),
    output:
        figures=[report(f"results/{{scene}}/deliverables/control_{s}.png", caption="../report/control.rst", category="{scene}", subcategory="001 part 7 control") for s in CONTROL_SCENARIOS],
        metrics="results/{scene}/metrics/control.json",
        rrd="results/{scene}/recordings/control.rrd",
    params:
        cfg=P["control"],
        arm=P["arm"],
        targets=",".join(TARGET_NAMES),
    wildcard_constraints:
        scene=one_of(WORKSHEET),
    log:
        "logs/{scene}/control.log",
    resources:
        mem_mb=500,
    shell:
        "{PY:q} -m pipeline.stages.control --scene {wildcards.scene} --params {params.cfg:q} --arm {params.arm:q}"
        " --worksheet {input.worksheet} --targets {params.targets:q} --out-dir results/{wildcards.scene}/deliverables"
        " --out-metrics {output.metrics} --recording {output.rrd} 2> {log}"
