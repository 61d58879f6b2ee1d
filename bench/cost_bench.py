"""Cost benchmark: time and peak memory of one alignment per camera preset, this tree against
another (a reference checkout) on the very same scenes, in one run.

The scenes are the camera benchmark's (``bench.camera_bench.scene_specs``: random placements,
±50 mm / ±15° and ±150 mm / ±45°, and scenes that must be refused), rendered once into a
temporary folder by this tree. Each scene is then aligned in a fresh child process per tree
(``PYTHONPATH`` set to that tree, so it imports that tree's packages), the two trees taking
turns in which goes first, with the pose benchmark's pipeline configuration of that tree
(``bench.pose_bench.pipeline_config``). A child reports the pipeline's own
``timings_ms.total`` (and ``cached``: without the model-sampling stage, as for a cell with a
fixed camera, whose model samples are cached), the verdict, the error against the truth and
its peak resident memory (``resource.getrusage``: the process's high-water mark, imports and
the scene's frames included).

Seeds: ``--seed 0`` (the default) draws the camera benchmark's tuning seeds (below 10**6);
the held-out acceptance seeds (``--seed 29``) belong to ``bench.camera_bench``.

    nice -n 10 .venv/bin/python -m bench.cost_bench --reference ../base --out bench/results/cost
    .venv/bin/python -m bench.cost_bench --presets kinect_v2 --local 1 --global 0 --refused 0

Writes ``OUT/cost.json`` (rows per scene and tree, the summary per preset) and prints a table:
per preset and tree the median total over the accepted and over the refused scenes, the ratio
this tree / reference of those medians and of each scene's total, and the largest peak memory.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Run in a child with the tree on PYTHONPATH: align one scene folder, print one JSON line.
CHILD = r"""
import json, resource, sys
import numpy as np
from bench.pose_bench import pipeline_config, rotation_error_deg, vertex_errors_mm
from cad.mesh import load_mesh
from cad.scene import load_scene
from weldcorr.part_model import PartModel
from weldcorr.pipeline import run_alignment
folder, set_name = sys.argv[1], sys.argv[2]
scene = load_scene(folder)
part = PartModel.load(scene.model_path, units="mm")
V = np.asarray(load_mesh(scene.model_path, "mm").vertices)
res = run_alignment(part, scene.frames, scene.T_base_camera, pipeline_config(set_name))
err = vertex_errors_mm(V, scene.C_true, res.correction)
t = {k: float(v) for k, v in res.timings_ms.items()}
print("COST " + json.dumps({
    "accepted": bool(res.accepted), "mean_mm": float(err.mean()), "max_mm": float(err.max()),
    "rot_deg": float(rotation_error_deg(scene.C_true, res.correction)),
    "total_ms": t.get("total"), "cached_ms": t.get("total", 0.0) - t.get("model", 0.0),
    "timings_ms": t,
    "reasons": [str(r.code.value) for r in res.reasons],
    "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))
"""

#: The figures the issue asks for, median total over accepted scenes (s); refused: 2 s.
TARGETS_S = {"kinect_v2": 0.3, "azure_kinect_nfov": 0.3, "d415": 0.5, "d435": 0.5,
             "zivid2_m70": 0.5, "zivid2plus_m60": 1.0}
REFUSED_TARGET_S = 2.0
MEMORY_TARGET_MB = 2048.0


def run_child(tree: Path, folder: Path, set_name: str, timeout_s: float) -> dict:
    """Align the scene ``folder`` with the packages of ``tree`` in a fresh process."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    try:
        proc = subprocess.run([sys.executable, "-c", CHILD, str(folder), set_name], cwd=tree,
                              env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout_s:.0f} s"}
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith("COST "):
            return json.loads(line[5:])
    return {"error": (proc.stderr.strip().splitlines() or ["no output"])[-1][:300]}


def _median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return a / b if a is not None and b else None


def summarize(rows: list[dict], trees: list[str]) -> list[dict]:
    """Per preset and tree: median total accepted / refused (ms), the largest peak memory
    (MB), the in-target count; with a reference, the ratios."""
    out = []
    for preset in dict.fromkeys(r["preset"] for r in rows):
        mine = [r for r in rows if r["preset"] == preset]
        entry: dict = {"preset": preset, "scenes": len({r["name"] for r in mine})}
        for tree in trees:
            ok = [r for r in mine if r["tree"] == tree and "error" not in r]
            entry[tree] = {
                "accepted": sum(r["accepted"] for r in ok),
                "in_target": sum(r["in_target"] for r in ok),  # whatever the verdict
                "accepted_in_target": sum(r["accepted"] and r["in_target"] for r in ok),
                "accepted_outside": sum(r["accepted"] and not r["in_target"] for r in ok),
                "median_accepted_ms": _median([r["total_ms"] for r in ok if r["accepted"]]),
                "median_refused_ms": _median([r["total_ms"] for r in ok if not r["accepted"]]),
                "median_accepted_cached_ms": _median([r["cached_ms"] for r in ok
                                                      if r["accepted"]]),
                "peak_rss_mb": max((r["peak_rss_mb"] for r in ok), default=None),
                "errors": sum("error" in r for r in mine if r["tree"] == tree),
            }
        if len(trees) == 2:
            cur, ref = (entry[t] for t in trees)
            by_name = {(r["name"], r["tree"]): r for r in mine if "error" not in r}
            per_scene = [by_name[(n, trees[0])]["total_ms"] / by_name[(n, trees[1])]["total_ms"]
                         for n in {r["name"] for r in mine}
                         if (n, trees[0]) in by_name and (n, trees[1]) in by_name]
            entry["ratio_accepted"] = _ratio(cur["median_accepted_ms"], ref["median_accepted_ms"])
            entry["ratio_refused"] = _ratio(cur["median_refused_ms"], ref["median_refused_ms"])
            entry["median_scene_ratio"] = _median(per_scene)
            entry["ratio_accepted_cached"] = _ratio(cur["median_accepted_cached_ms"],
                                                    ref["median_accepted_cached_ms"])
        out.append(entry)
    return out


def _s(ms: float | None) -> str:
    return "-" if ms is None else f"{ms / 1e3:.2f}"


def _x(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def print_table(summary: list[dict], trees: list[str]) -> None:
    cur = trees[0]
    head = ("| preset | scenes | accepted: in target / outside | median accepted (s) | "
            "median refused (s) | peak memory (MB) |")
    if len(trees) == 2:
        head += (" reference accepted: in target / outside | reference accepted / refused (s) | "
                 "ratio accepted / refused / per scene |")
    print(head)
    print("|" + "---|" * head.count(" |"))
    for e in summary:
        c = e[cur]
        line = (f"| {e['preset']} | {e['scenes']} | {c['accepted_in_target']} / "
                f"{c['accepted_outside']} | {_s(c['median_accepted_ms'])} | "
                f"{_s(c['median_refused_ms'])} | "
                f"{'-' if c['peak_rss_mb'] is None else round(c['peak_rss_mb'])} |")
        if len(trees) == 2:
            r = e[trees[1]]
            line += (f" {r['accepted_in_target']} / {r['accepted_outside']} | "
                     f"{_s(r['median_accepted_ms'])} / "
                     f"{_s(r['median_refused_ms'])} | {_x(e['ratio_accepted'])} / "
                     f"{_x(e['ratio_refused'])} / {_x(e['median_scene_ratio'])} |")
        print(line)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", default=",".join(TARGETS_S), help="comma-separated presets")
    ap.add_argument("--parts", default="bracket,tframe,flange,tunnel,pipe",
                    help="comma-separated parts, in turn")
    ap.add_argument("--local", type=int, default=3, metavar="N", help="±50 mm scenes per preset")
    ap.add_argument("--global", dest="global_", type=int, default=1, metavar="N",
                    help="±150 mm scenes per preset")
    ap.add_argument("--refused", type=int, default=1, metavar="N",
                    help="scenes per preset that must be refused (part missing, swapped, half "
                    "hidden, in turn)")
    ap.add_argument("--seed", type=int, default=0,
                    help="seed base (0: tuning seeds; see bench.camera_bench)")
    ap.add_argument("--reference", type=Path, default=None,
                    help="another checkout of the project to compare with (its packages are "
                    "imported from there); without it only this tree runs")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "cost")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per alignment")
    args = ap.parse_args(argv)

    from bench.camera_bench import TARGET_M, _frames, scene_specs
    from bench.pose_bench import TARGET_MAX_MM, TARGET_MEAN_MM, TARGET_ROT_DEG
    from cad.camera import default_camera_pose
    from cad.scene import write_scene

    presets = [p.strip() for p in args.presets.split(",") if p.strip()]
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    specs = scene_specs(presets, parts, {"local": args.local, "global": args.global_,
                                         "adversarial": args.refused}, args.seed)
    trees = {"current": ROOT}
    if args.reference is not None:
        ref = args.reference.resolve()
        if not (ref / "weldcorr" / "pipeline.py").is_file():
            print(f"--reference {ref}: not a checkout of this project", file=sys.stderr)
            return 2
        trees["reference"] = ref
    names = list(trees)
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    rows: list[dict] = []
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cost_bench_") as tmp:
        for i, spec in enumerate(specs):
            T_bc = default_camera_pose(TARGET_M, spec["distance_m"], spec["tilt_deg"],
                                       spec["azimuth_deg"])
            folder = write_scene(Path(tmp) / spec["name"], part=spec["part"], C=spec["C"],
                                 n_frames=_frames(spec["preset"]), seed=spec["seed"],
                                 T_base_camera=T_bc, camera=spec["preset"], **spec["opts"])
            set_name = "local" if spec["set"] == "adversarial" else spec["set"]
            order = names if i % 2 == 0 else names[::-1]  # take turns in going first
            for tree in order:
                r = run_child(trees[tree], folder, set_name, args.timeout)
                truth = not spec["opts"].get("missing_part") and not spec["opts"].get(
                    "swap_part")
                if "error" not in r:
                    r["in_target"] = bool(truth and r["mean_mm"] <= TARGET_MEAN_MM
                                          and r["max_mm"] <= TARGET_MAX_MM
                                          and r["rot_deg"] <= TARGET_ROT_DEG)
                rows.append({"name": spec["name"], "preset": spec["preset"],
                             "set": spec["set"], "part": spec["part"], "seed": spec["seed"],
                             "tree": tree, **r})
                print(f"{spec['name']:28s} {spec['part']:8s} {tree:9s} " + (
                    f"ERROR {r['error']}" if "error" in r else
                    f"{'ACC' if r['accepted'] else 'rej'} {r['mean_mm']:8.3f} mm "
                    f"{r['total_ms'] / 1e3:6.2f} s {r['peak_rss_mb']:6.0f} MB"), flush=True)
            summary = summarize(rows, names)
            (args.out / "cost.json").write_text(json.dumps(
                {"trees": {k: str(v) for k, v in trees.items()}, "seed": args.seed,
                 "load_average": load, "complete": i == len(specs) - 1, "rows": rows,
                 "summary": summary, "targets_s": TARGETS_S,
                 "refused_target_s": REFUSED_TARGET_S, "memory_target_mb": MEMORY_TARGET_MB},
                indent=1))
    try:
        load_end = os.getloadavg()
    except OSError:
        load_end = None
    print_table(summarize(rows, names), names)
    print(f"load average at the start {load}, at the end {load_end}")
    print(f"wrote {args.out / 'cost.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
