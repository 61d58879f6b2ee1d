"""bench is a package: every script imports as ``bench.<name>`` without editing ``sys.path``,
and no library package carries a benchmark script."""

import ast
import importlib
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = sorted(p for p in (ROOT / "bench").glob("*.py") if p.name != "__init__.py")


def _touches_sys_path(tree: ast.AST) -> bool:
    return any(isinstance(node, ast.Attribute) and node.attr == "path"
               and isinstance(node.value, ast.Name) and node.value.id == "sys"
               for node in ast.walk(tree))


def _imported_bench_modules(tree: ast.AST) -> set[str]:
    """The ``bench.X`` modules a module's source imports (``from bench.X import``, ``import
    bench.X``, ``from bench import X``)."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module.startswith("bench."):
                out.add(node.module.split(".")[1])
            elif node.module == "bench":
                out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[1] for a in node.names if a.name.startswith("bench."))
    return out


def test_every_bench_script_imports_as_a_module_with_a_main():
    """A bench module is a script (a callable ``main``) or a part of one: imported by a bench
    module that has a ``main``, and without a ``__main__`` block of its own."""
    assert len(SCRIPTS) >= 6
    mains, parts, used = set(), {}, set()
    for path in SCRIPTS:
        mod = importlib.import_module(f"bench.{path.stem}")
        tree = ast.parse(path.read_text())
        assert not _touches_sys_path(tree), f"{path.name} edits sys.path"
        if callable(getattr(mod, "main", None)):
            mains.add(path.stem)
            used |= _imported_bench_modules(tree)
        else:
            parts[path.stem] = "__main__" in path.read_text()
    assert len(mains) >= 6
    for name, has_main_block in parts.items():
        assert name in used, f"bench/{name}.py has no main() and no bench script imports it"
        assert not has_main_block, f"bench/{name}.py runs as a script but has no main()"


def test_no_library_package_holds_a_benchmark_script():
    for package in ("kvp_client", "fake_controller", "cad", "weldcorr"):
        for path in (ROOT / package).rglob("*.py"):
            text = path.read_text()
            assert "import bench" not in text and "from bench" not in text, path
    assert importlib.util.find_spec("cad.timing") is None  # lives on as bench.cad_timing
    assert callable(importlib.import_module("bench.cad_timing").median_ms)


def test_cad_timing_help_prints_usage_and_runs_nothing():
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-m", "bench.cad_timing", "--help"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("usage: python -m bench.cad_timing")
    assert "load_mesh" not in run.stdout  # the benchmark did not run
    bad = subprocess.run([sys.executable, "-m", "bench.cad_timing", "--nope"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "unrecognized arguments" in bad.stderr
