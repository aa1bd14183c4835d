"""Imports point down the layers and never back up; only plots imports matplotlib."""

import ast
import pathlib

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "varigain"
# lower layers may not import the higher ones
ORDER = [
    "errors",
    "files",
    "outputs",
    "bundles",
    "numba_inline",
    "numerics",
    "models",
    "control",
    "plant",
    "trajectories",
    "result",
    "loop",
    "simulate",
    "step",
    "external",
    "peers",
    "mujoco_plant",
    "design",
    "metrics",
    "plots",
    "pictures",
    "replay",
    "html_report",
    "scenario",
    "sweep",
    "checks",
    "figures",
    "wording",
    "side_by_side",
    "report",
    "runner",
    "design_job",
    "auto_design",
    "view",
    "cli",
    "entry",
]
# a module may import only those before it in ORDER (control and plant are siblings)
SIBLINGS = {("control", "plant"), ("plant", "control")}
FORBIDDEN = {
    layer: set(ORDER[i + 1 :]) | {b for a, b in SIBLINGS if a == layer}
    for i, layer in enumerate(ORDER)
}


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module == "varigain":
            yield from (f"varigain.{a.name}" for a in node.names)  # from varigain import X
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_layers_and_matplotlib():
    files = list(SRC.rglob("*.py"))
    assert len(files) > 5
    for path in files:
        rel = path.relative_to(SRC)
        layer = rel.parts[0].removesuffix(".py")
        if layer == "__init__":
            continue
        for name in _imports(path):
            if name.startswith("matplotlib"):
                assert layer == "plots", f"{rel} imports matplotlib"
            if name.startswith("varigain."):
                target = name.split(".")[1]
                assert target not in FORBIDDEN.get(layer, set()), f"{rel} imports {name}"


def test_the_layer_test_sees_both_import_forms(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text(
        "from varigain import cli\nimport varigain.runner\nfrom varigain.cli import main\n"
    )
    assert set(_imports(probe)) == {"varigain.cli", "varigain.runner"}


#: No compiled kernel takes more than this many arguments: each concern passes as one bundle
#: (varigain.bundles), so adding a datum changes a bundle, not every signature on the way.
MAX_KERNEL_ARGUMENTS = 8


def _kernels(path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.FunctionDef) and any(
            "njit" in ast.unparse(d) for d in node.decorator_list
        ):
            yield node.name, len(node.args.args)


def test_no_compiled_kernel_takes_more_than_eight_arguments():
    found = {(p.name, name): k for p in SRC.rglob("*.py") for name, k in _kernels(p)}
    assert len(found) > 20  # the scan sees the kernels
    wide = {key: k for key, k in found.items() if k > MAX_KERNEL_ARGUMENTS}
    assert not wide, f"kernels with more than {MAX_KERNEL_ARGUMENTS} arguments: {wide}"


def test_the_kernel_scan_sees_a_wide_kernel(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("@njit(cache=True)\ndef wide(a, b, c, d, e, f, g, h, i):\n    pass\n")
    assert list(_kernels(probe)) == [("wide", 9)]
