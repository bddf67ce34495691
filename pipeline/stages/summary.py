"""Stage: the run's summary of a scene: every metric as one table row (for Snakemake's report),
or the scene's default Rerun blueprint (one tab per stage)."""

from __future__ import annotations

import json
from pathlib import Path

from pipeline import io, record
from pipeline.stages._cli import parser, run

STAGE = "summary"


def flatten(prefix: str, value, rows: list) -> None:
    """``(key path, value)`` rows; short numeric lists stay one value, matrices become JSON."""
    if isinstance(value, dict):
        for k, v in value.items():
            flatten(f"{prefix}.{k}" if prefix else str(k), v, rows)
    elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        for i, v in enumerate(value):
            flatten(f"{prefix}[{i}]", v, rows)
    else:
        rows.append((prefix, json.dumps(value) if isinstance(value, list) else value))


def main(args) -> None:
    if args.blueprint:
        record.save_run_blueprint(args.blueprint, [s for s in args.stages.split(",") if s])
        return
    lines = ["stage\tmetric\tvalue"]
    for path in args.metrics:
        rows: list = []
        flatten("", io.read_json(path), rows)
        lines += [f"{Path(path).stem}\t{k}\t{v}" for k, v in rows]
    io.write_text(args.out, "\n".join(lines) + "\n")


def cli(argv=None) -> None:
    p = parser(STAGE, __doc__.splitlines()[0])
    p.add_argument("--out", default=None, help="the metrics table (TSV)")
    p.add_argument("--blueprint", default=None, help="write the scene's blueprint (.rbl) instead")
    p.add_argument("--stages", default="", help="comma-separated stage names (blueprint tabs)")
    p.add_argument("metrics", nargs="*", help="the stages' metrics JSON files")
    args = p.parse_args(argv)
    run(STAGE, main, args, [Path(a) for a in (args.out, args.blueprint) if a])


if __name__ == "__main__":
    cli()
