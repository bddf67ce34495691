# Rendering of synthetic scenes into the scene-folder layout (pipeline/stages/render_scene.py).

RENDER_CODE = code("camera.py", "geometry.py", "render/raycast.py", "render/texture.py", "stages/render_scene.py")


rule render_floore:
    input:
        code=RENDER_CODE + code("render/floore.py", "draw.py"),
    output:
        images=expand(
            "results/{{scene}}/scene/{name}",
            name=(layout.FLOOR1, layout.FLOOR2, layout.FLOOR3, layout.FLOOR6, layout.FLOOR7, layout.FLOOR6_WORLD),
        ),
        clicks=expand(
            "results/{{scene}}/scene/{name}",
            name=(layout.FLOOR2_FLOOR3, layout.FLOOR2_TILES, layout.FLOOR6_FLOOR7, layout.FLOOR6_WORLD_CSV),
        ),
        truth=f"results/{{scene}}/scene/{layout.TRUTH_FLOORE}",
        masks=f"results/{{scene}}/scene/{layout.TRUTH_MASKS}",
        rrd="results/{scene}/recordings/scene.rrd",
    params:
        render=P["render"],
        scene=scene_param,
    wildcard_constraints:
        scene=one_of(set(SYNTHETIC) & set(FLOORE)),
    log:
        "logs/{scene}/render_floore.log",
    resources:
        mem_mb=800,
    shell:
        "{PY:q} -m pipeline.stages.render_scene --scene {wildcards.scene} --params {params.render:q}"
        " --scene-params {params.scene:q} --out-dir results/{wildcards.scene}/scene --recording {output.rrd} 2> {log}"


rule render_worksheet:
    input:
        code=RENDER_CODE + code("render/worksheet.py", "render/floore.py", "seed001.py"),
    output:
        sheet=f"results/{{scene}}/scene/{layout.SHEET}",
        truth=f"results/{{scene}}/scene/{layout.TRUTH_WORKSHEET}",
        rrd="results/{scene}/recordings/scene.rrd",
    params:
        render=P["render_worksheet"],
        scene=scene_param,
    wildcard_constraints:
        scene=one_of(set(SYNTHETIC) & set(WORKSHEET)),
    log:
        "logs/{scene}/render_worksheet.log",
    resources:
        mem_mb=800,
    shell:
        "{PY:q} -m pipeline.stages.render_scene --scene {wildcards.scene} --params {params.render:q}"
        " --scene-params {params.scene:q} --out-dir results/{wildcards.scene}/scene --recording {output.rrd} 2> {log}"


rule render_checks:
    input:
        code=RENDER_CODE + code("render/floore.py", "render/board.py", "render/checks.py", "draw.py"),
    output:
        images=expand("results/{{scene}}/scene/{name}", name=(*layout.CHECKS, layout.CHECK_EXT, layout.CHECK_CONVENTION)),
        truth=f"results/{{scene}}/scene/{layout.TRUTH_CALIBRATION}",
        rrd="results/{scene}/recordings/scene_checks.rrd",
    params:
        render=P["render"],
        scene=scene_param,
    wildcard_constraints:
        scene=one_of(set(SYNTHETIC) & set(FLOORE)),
    log:
        "logs/{scene}/render_checks.log",
    resources:
        mem_mb=800,
    shell:
        "{PY:q} -m pipeline.stages.render_scene --scene {wildcards.scene} --params {params.render:q} --part checks"
        " --scene-params {params.scene:q} --out-dir results/{wildcards.scene}/scene --recording {output.rrd} 2> {log}"


rule render_panorama:
    input:
        code=RENDER_CODE + code("render/floore.py", "render/skyline.py"),
    output:
        images=expand("results/{{scene}}/scene/{name}", name=(layout.LEFT, layout.RIGHT)),
        clicks=f"results/{{scene}}/scene/{layout.LEFT_RIGHT}",
        truth=f"results/{{scene}}/scene/{layout.TRUTH_PANORAMA}",
        ideal=f"results/{{scene}}/scene/{layout.TRUTH_PANORAMA_IDEAL}",
        rrd="results/{scene}/recordings/scene_panorama.rrd",
    params:
        render=P["render"],
        scene=scene_param,
    wildcard_constraints:
        scene=one_of(set(SYNTHETIC) & set(FLOORE)),
    log:
        "logs/{scene}/render_panorama.log",
    resources:
        mem_mb=800,
    shell:
        "{PY:q} -m pipeline.stages.render_scene --scene {wildcards.scene} --params {params.render:q} --part panorama"
        " --scene-params {params.scene:q} --out-dir results/{wildcards.scene}/scene --recording {output.rrd} 2> {log}"
