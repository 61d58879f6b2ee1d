"""Run ``bench.camera_bench`` or ``bench.cost_bench`` with pipeline settings overridden, as
``bench.pose_bench --pipeline`` does (``pose_bench.PIPELINE_OVERRIDES``, nested JSON): a
cell's ``[sensor]`` prior, say, or a ``[filters.budget]`` candidate.

For ``cost_bench`` the JSON gives each tree its own settings, ``{"current": {...},
"reference": {...}}`` (a tree left out runs the defaults; a key the reference's config does
not know is refused there): each alignment's child process applies its tree's.

    .venv/bin/python -m bench.with_pipeline camera_bench \\
        '{"sensor": {"correlation_px": 3.04}}' --seed 0 --presets d415 --local 8
    .venv/bin/python -m bench.with_pipeline cost_bench \\
        '{"current": {"sensor": {"correlation_px": 3.04}},
          "reference": {"sensor": {"correlation_px": 3.04}}}' \\
        --seed 0 --presets d415 --reference ../other-checkout
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

#: The environment variable the cost benchmark's child reads: {tree path: overrides}.
ENV = "WELDCORR_BENCH_PIPELINE"

#: Put before ``cost_bench.CHILD``: its tree's overrides, by the tree on its PYTHONPATH.
CHILD_PREFIX = f"""
import json as _json, os as _os
import bench.pose_bench as _pose_bench
_pose_bench.PIPELINE_OVERRIDES.update(
    _json.loads(_os.environ.get({ENV!r}, "{{}}")).get(_os.environ.get("PYTHONPATH", ""), {{}}))
"""


def _overrides(text: str) -> dict:
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise SystemExit(f"overrides: not JSON ({exc})") from None
    if not isinstance(value, dict):
        raise SystemExit("overrides: a JSON object, e.g. '{\"sensor\": {\"correlation_px\": 3}}'")
    return value


def _reference(argv: list[str]) -> str | None:
    for i, a in enumerate(argv):
        if a == "--reference" and i + 1 < len(argv):
            return str(Path(argv[i + 1]).resolve())
        if a.startswith("--reference="):
            return str(Path(a.split("=", 1)[1]).resolve())
    return None


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) < 2 or argv[0] not in ("camera_bench", "cost_bench"):
        print(__doc__.split("\n\n")[0], "\nusage: python -m bench.with_pipeline "
              "camera_bench|cost_bench JSON [ARGS...]", file=sys.stderr)
        return 2
    which, over, rest = argv[0], _overrides(argv[1]), argv[2:]
    import bench.pose_bench as pose_bench

    if which == "camera_bench":
        import bench.camera_bench as camera_bench

        pose_bench.PIPELINE_OVERRIDES.update(over)
        return camera_bench.main(rest)
    import bench.cost_bench as cost_bench

    unknown = set(over) - {"current", "reference"}
    if unknown:
        raise SystemExit(f"cost_bench overrides: keys 'current' and 'reference' only, not "
                         f"{', '.join(sorted(unknown))}")
    by_tree = {str(cost_bench.ROOT): over.get("current", {})}
    ref = _reference(rest)
    if ref is not None:
        by_tree[ref] = over.get("reference", {})
    os.environ[ENV] = json.dumps(by_tree)
    cost_bench.CHILD = CHILD_PREFIX + cost_bench.CHILD
    return cost_bench.main(rest)


if __name__ == "__main__":
    sys.exit(main())
