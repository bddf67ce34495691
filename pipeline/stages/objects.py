"""Stage: objects that stick out of the floor, and the robot's world map (seed 000 §3).

Deliverables: ``floor6_to_7.jpg`` and ``floor7_to_6.jpg`` (each view warped into the other by
the floor homography), ``diffImage.jpg`` (§3.1, in floor6's frame), ``binaryDiffImage.jpg``
(§3.2), ``worldmap.jpg`` (§3.3: floor6 with each object's centroid and ground-contact point and
their world positions) and ``sec3_3.mat`` (``imgpts``, ``worldpts``, ``H``, ``stats``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from pipeline import draw, io, layout, record
from pipeline.config import CorrespondencesConfig, ObjectsConfig, parse_slice
from pipeline.correspondences import (
    WORLD_COLUMNS,
)
from pipeline.detection import (
    clean_difference,
    colour_contacts,
    detect_non_planar_objects,
    distance_to_footprint,
    find_blobs,
    footprint_center,
    require_overlap,
    stats_matrix,
    tolerant_difference,
    warp_into,
)
from pipeline.errors import DegenerateGeometryError, InputFileError
from pipeline.geometry import apply_homography, estimate_homography, rms
from pipeline.stages._cli import log, optional_path, parser, run
from pipeline.stages._inputs import load_image_to_plane, load_pairs

STAGE = "objects"


def load_inputs(scene: Path, corr: CorrespondencesConfig):
    img6 = io.read_image(scene / layout.FLOOR6)
    img7 = io.read_image(scene / layout.FLOOR7)
    if img6.shape != img7.shape:
        raise InputFileError(
            f"{scene / layout.FLOOR7}: size {img7.shape[1]} x {img7.shape[0]} differs from "
            f"{layout.FLOOR6}'s {img6.shape[1]} x {img6.shape[0]}; the two views must come from one camera"
        )
    pair_file = scene / layout.FLOOR6_FLOOR7
    p6, p7 = load_pairs(pair_file, img6.shape, img7.shape, corr)
    world_file = scene / layout.FLOOR6_WORLD_CSV
    imgpts, worldpts = load_image_to_plane(world_file, WORLD_COLUMNS, img6.shape, corr, "world")
    return img6, img7, (p6, p7, str(pair_file)), (imgpts, worldpts, str(world_file))


def fit(p1, p2, source, refine):
    est = estimate_homography(p1, p2, refine=refine)
    if not est:
        raise DegenerateGeometryError(f"{source}: {est.reason}")
    return est


def score(blobs, lab, H_world, truth, masks) -> dict:
    """Match blobs to the true objects by their overlap with the objects' floor6 masks."""
    objs = truth["objects"]
    solid = [o for o in objs if o["solid"]]
    overlaps = np.zeros((len(blobs), len(objs)), dtype=np.int64)
    for bi, b in enumerate(blobs):
        region = lab == b.label
        for oi, o in enumerate(objs):
            overlaps[bi, oi] = int(np.count_nonzero(region & masks[f"floor6/{o['name']}"]))
    owner = [int(np.argmax(row)) if row.max() > 0 else -1 for row in overlaps]
    per_object = {}
    for oi, o in enumerate(objs):
        mine = [bi for bi, own in enumerate(owner) if own == oi]
        entry = {"solid": o["solid"], "detected": bool(mine), "n_blobs": len(mine)}
        if mine:
            best = max(mine, key=lambda bi: blobs[bi].area_px)
            region = np.isin(lab, [blobs[bi].label for bi in mine])
            mask = masks[f"floor6/{o['name']}"]
            entry["mask_iou"] = float(np.count_nonzero(region & mask) / np.count_nonzero(region | mask))
            b = blobs[best]
            cw = apply_homography(H_world, [b.centroid])[0]
            kw = apply_homography(H_world, [b.contact])[0]
            fp = o["footprint_world_m"]
            entry["centroid_world_error_m"] = float(np.linalg.norm(cw - footprint_center(o["kind"], fp)))
            entry["contact_world_error_m"] = distance_to_footprint(kw, o["kind"], fp)
        per_object[o["name"]] = entry
    false_blobs = sum(1 for own in owner if own == -1)
    on_solid = sum(1 for own in owner if own >= 0 and objs[own]["solid"])
    flat = [o["name"] for o in objs if not o["solid"]]
    return {
        "objects": per_object,
        "precision": on_solid / len(blobs) if blobs else float("nan"),
        "recall": sum(per_object[o["name"]]["detected"] for o in solid) / len(solid),
        "false_blobs": false_blobs,
        "flat_object_reported": any(per_object[n]["detected"] for n in flat),
    }


def main(args) -> None:
    cfg: ObjectsConfig = parse_slice(ObjectsConfig, args.params, STAGE)
    corr: CorrespondencesConfig = parse_slice(CorrespondencesConfig, args.correspondences, "correspondences")
    img6, img7, (p6, p7, pair_src), (imgpts, worldpts, world_src) = load_inputs(Path(args.scene_dir), corr)

    est = fit(p6, p7, pair_src, cfg.refine)
    H76 = est.H
    H67 = np.linalg.inv(H76)
    log.info(
        "floor homography floor6 -> floor7 from %d floor points, transfer RMS %.3f px",
        est.n_points,
        rms(est.residuals_px),
    )
    warp_6_to_7, _ = warp_into(img6, H76, img7.shape)
    warp_7_to_6, _ = warp_into(img7, H67, img6.shape)
    diff, overlap = detect_non_planar_objects(img7, img6, H67)
    require_overlap(overlap, cfg.min_overlap_fraction)
    cleaned_input = (
        tolerant_difference(img6, warp_7_to_6, overlap, cfg.align_tolerance_px) if cfg.align_tolerance_px else diff
    )
    binary = clean_difference(
        cleaned_input,
        overlap,
        threshold=cfg.threshold,
        median_ksize=cfg.median_ksize,
        open_radius=cfg.open_radius,
        close_radius=cfg.close_radius,
        min_area_px=cfg.min_area_px,
        border_px=cfg.border_px,
    )
    lab, blobs = find_blobs(binary, contact_band_px=cfg.contact_band_px)
    log.info("%d blobs after clean-up", len(blobs))

    wfit = fit(imgpts, worldpts, world_src, cfg.refine)
    H_world = wfit.H
    stats = stats_matrix(blobs, H_world)
    if cfg.contact_method == "colour" and blobs:
        grown = colour_contacts(
            img6,
            lab,
            blobs,
            overlap,
            tol=cfg.contact_colour_tol,
            band_px=cfg.contact_band_px,
            max_extend_px=cfg.contact_max_extend_px,
        )
        blobs = [dataclasses.replace(b, contact=c) for b, c in zip(blobs, grown)]
    contacts = np.array([b.contact for b in blobs]).reshape(-1, 2)
    contacts_world = apply_homography(H_world, contacts) if len(blobs) else np.zeros((0, 2))

    metrics = {
        "n_points": est.n_points,
        "residual_rms_px": rms(est.residuals_px),
        "H_7_from_6": H76,
        "overlap_pct": 100.0 * float(overlap.mean()),
        "world_fit_residual_rms_m": rms(wfit.residuals_px),
        "n_blobs": len(blobs),
        "contact_method": cfg.contact_method,
        "blobs": [
            {
                "centroid_px": b.centroid,
                "contact_px": b.contact,
                "area_px": b.area_px,
                "centroid_world_m": stats[2:, k].tolist(),
                "contact_world_m": contacts_world[k].tolist(),
            }
            for k, b in enumerate(blobs)
        ],
    }
    truth = io.read_json(args.truth) if args.truth else None
    if truth is not None:
        masks = io.read_masks(args.masks)
        metrics.update(score(blobs, lab, H_world, truth, masks))
        H_true = np.asarray(truth["homographies"]["floor7_from_floor6"])
        grid = np.array([[x, y] for x in range(0, img6.shape[1], 16) for y in range(0, img6.shape[0], 16)], float)
        metrics["h_transfer_rms_px"] = rms(
            np.linalg.norm(apply_homography(H76, grid) - apply_homography(H_true, grid), axis=1)
        )

    worldmap = draw.draw_labelled_points(
        img6, stats[:2].T, [f"c ({x:.2f}, {y:.2f}) m" for x, y in stats[2:].T], color=(255, 255, 0)
    )
    worldmap = draw.draw_labelled_points(
        worldmap, contacts, [f"g ({x:.2f}, {y:.2f}) m" for x, y in contacts_world], color=(0, 255, 255)
    )
    if not blobs:
        worldmap = draw.caption(worldmap, "no objects detected")

    out = Path(args.out_dir)
    io.write_image(out / "floor6_to_7.jpg", warp_6_to_7, jpeg_quality=cfg.jpeg_quality)
    io.write_image(out / "floor7_to_6.jpg", warp_7_to_6, jpeg_quality=cfg.jpeg_quality)
    io.write_image(out / "diffImage.jpg", diff, jpeg_quality=cfg.jpeg_quality)
    io.write_image(out / "binaryDiffImage.jpg", (binary * 255).astype(np.uint8), jpeg_quality=cfg.jpeg_quality)
    io.write_image(out / "worldmap.jpg", worldmap, jpeg_quality=cfg.jpeg_quality)
    io.write_mat(out / "sec3_3.mat", {"imgpts": imgpts, "worldpts": worldpts, "H": H_world, "stats": stats})
    io.write_labels(args.out_labels, lab)
    io.write_json(args.out_metrics, metrics)

    views = ["floor6", "floor7", "floor7_to_6", "diff", "binary", "worldmap"]
    with record.recording(
        args.recording, scene=args.scene, stage=STAGE, blueprint=record.image_views(STAGE, views)
    ) as rec:
        record.log_image(rec, f"/{STAGE}/floor6/image", img6)
        record.log_points(rec, f"/{STAGE}/floor6/image/floor_points", p6)
        record.log_image(rec, f"/{STAGE}/floor7/image", img7)
        record.log_points(rec, f"/{STAGE}/floor7/image/floor_points", p7)
        record.log_image(rec, f"/{STAGE}/floor7_to_6/image", warp_7_to_6)
        record.log_heatmap(rec, f"/{STAGE}/diff/image", diff.max(axis=2))
        record.log_segmentation(rec, f"/{STAGE}/binary/image", lab)
        record.log_points(
            rec, f"/{STAGE}/binary/image/centroids", stats[:2].T, labels=[f"{k + 1}" for k in range(len(blobs))]
        )
        record.log_points(rec, f"/{STAGE}/binary/image/contacts", contacts, color=record.COLORS["predicted"])
        record.log_image(rec, f"/{STAGE}/worldmap/image", worldmap)
        record.log_world_map(rec, "/world/map", contacts_world, stats[2:].T, truth=truth)


def cli(argv=None) -> None:
    p = parser(STAGE, __doc__.splitlines()[0])
    p.add_argument("--correspondences", required=True, help="the correspondences config slice as JSON")
    p.add_argument("--scene-dir", required=True)
    p.add_argument("--truth", type=optional_path, default=None)
    p.add_argument("--masks", type=optional_path, default=None)
    p.add_argument("--out-dir", required=True)
    p.add_argument("--out-labels", required=True, help="the blob label image of floor6 (16-bit PNG)")
    p.add_argument("--out-metrics", required=True)
    p.add_argument("--recording", required=True)
    args = p.parse_args(argv)
    out = Path(args.out_dir)
    files = [Path(args.out_labels)] + [
        out / f
        for f in (
            "floor6_to_7.jpg",
            "floor7_to_6.jpg",
            "diffImage.jpg",
            "binaryDiffImage.jpg",
            "worldmap.jpg",
            "sec3_3.mat",
        )
    ]
    run(STAGE, main, args, files + [Path(args.out_metrics), Path(args.recording)])


if __name__ == "__main__":
    cli()
