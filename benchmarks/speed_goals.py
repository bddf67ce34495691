"""The speed goals, each beside a baseline commit in the same run: clean build, own-photo scene,
12-megapixel scene, no-op rerun, and the plan of 800 scenes; and the same bytes on 1 and 2 cores.

Run from the repository root:  python benchmarks/speed_goals.py --baseline REV   (about 6 minutes)

Goals (2 cores): the default config's clean build in at most 15 s; the default world's
photographs as a folder scene in at most 4 s; the same photographs upscaled to 12 MP
(3840 x 2880) in at most 12 s; a no-op rerun in at most 1 s; the dry run of 800 folder scenes no
slower than the baseline's (3 % allowed for timing noise). Both sides' sources are compiled to
bytecode first, so neither pays for it in its first run; then each measurement runs on one side
and then the other, once (wall times on this machine vary by about 15 % from run to run: repeat
the script before trusting a small difference; each row also gives the CPU time of Snakemake
and all its jobs, which moves far less). The folder scene is also built on 1 core, and
its deliverables must be byte-identical to the 2-core build's.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _workflow import timed_run_cpu as timed  # noqa: E402  (wall and CPU seconds of one run)
from rule_memory import upscale_scene  # noqa: E402

BIG_LIMITS = {s: {"max_output_pixels": 400_000_000} for s in ("homography", "warps", "overhead", "mosaic")}


def copy_working_tree(dest: Path) -> Path:
    """The repository's tracked and untracked (not ignored) files, as they are, in ``dest``."""
    listed = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z", "-co", "--exclude-standard"], check=True, capture_output=True)
    for rel in filter(None, listed.stdout.decode().split("\0")):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    return dest


def fresh(path: Path) -> Path:
    shutil.rmtree(path, ignore_errors=True)
    path.mkdir(parents=True)
    return path


def digest(folder: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(folder.rglob("*")):
        if f.is_file():
            h.update(f.relative_to(folder).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="the commit to compare with (checked out in a temporary worktree)")
    ap.add_argument("--scenes", type=int, default=800, help="folder scenes in the plan measurement")
    args = ap.parse_args()
    print(f"# speed goals, {time.strftime('%Y-%m-%d')}, {platform.machine()}, {os.cpu_count()} cores")
    root = Path(tempfile.mkdtemp(prefix="floore-speed-"))
    tree = root / "baseline"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), args.baseline], check=True, capture_output=True)
    # the working tree is measured from a copy beside the baseline's: the same dry run from the
    # repository's own folder measured about 10 % slower than from a copy of it in the temporary
    # folder, which would count against the working tree
    work = copy_working_tree(root / "working")
    sides = {args.baseline: tree, "working tree": work}
    for src in sides.values():
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(src / "pipeline")], check=True, capture_output=True)
    rows: list[tuple[str, float, dict[str, tuple[float, float]]]] = []
    try:
        clean = {name: timed(src, fresh(root / f"clean-{i}")) for i, (name, src) in enumerate(sides.items())}
        rows.append(("clean build, default config", 15.0, clean))
        noop = {name: timed(src, root / f"clean-{i}") for i, (name, src) in enumerate(sides.items())}
        rows.append(("no-op rerun, default config", 1.0, noop))

        photos = root / "photos"
        shutil.copytree(root / "clean-1" / "results" / "floore" / "scene", photos, ignore=shutil.ignore_patterns("truth"))
        cfg = root / "photos.yaml"
        cfg.write_text(yaml.safe_dump({"scenes": {"photos": {"source": "folder", "path": str(photos)}}}))
        folder = {name: timed(src, fresh(root / f"folder-{i}"), configfile=cfg) for i, (name, src) in enumerate(sides.items())}
        rows.append(("folder scene (the default world's photographs)", 4.0, folder))
        one_core = fresh(root / "folder-1core")
        timed(work, one_core, configfile=cfg, cores=1)
        same = digest(root / "folder-1" / "results" / "photos" / "deliverables") == digest(one_core / "results" / "photos" / "deliverables")

        upscale_scene(root / "clean-1" / "results" / "floore" / "scene", root / "photos12mp")
        big_cfg = root / "photos12mp.yaml"
        big_cfg.write_text(yaml.safe_dump({"scenes": {"photos12mp": {"source": "folder", "path": str(root / "photos12mp")}}, **BIG_LIMITS}))
        big = {name: timed(src, fresh(root / f"big-{i}"), configfile=big_cfg) for i, (name, src) in enumerate(sides.items())}
        rows.append(("12 MP folder scene (3840 x 2880)", 12.0, big))

        many_cfg = root / "many.yaml"
        scenes = {f"s{k}": {"source": "folder", "path": str(photos)} for k in range(args.scenes)}
        many_cfg.write_text(yaml.safe_dump({"scenes": scenes}))
        plan = {name: timed(src, fresh(root / f"plan-{i}"), "-n", configfile=many_cfg) for i, (name, src) in enumerate(sides.items())}
        rows.append((f"dry run of {args.scenes} folder scenes", plan[args.baseline][0] * 1.03, plan))
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)

    print()
    print(f"| measurement | {args.baseline} (s) | working tree (s) | goal (s) | met | CPU {args.baseline} (s) | CPU working tree (s) |")
    print("|---|---:|---:|---:|---|---:|---:|")
    for what, goal, t in rows:
        (wall0, cpu0), (wall1, cpu1) = t[args.baseline], t["working tree"]
        print(f"| {what} | {wall0:.2f} | {wall1:.2f} | {goal:.1f} | {'yes' if wall1 <= goal else 'NO'} | {cpu0:.1f} | {cpu1:.1f} |")
    print()
    print("Goals are wall times; the CPU columns are user and system time of Snakemake and all its jobs.")
    print()
    print(f"Folder scene on 1 core and on 2 cores: deliverables {'byte-identical' if same else 'DIFFER'}.")
    shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
