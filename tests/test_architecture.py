"""Imports point down the layers and never back up; only output/plots imports matplotlib.

A layer is a top-level module, a package, or a module inside a package (``output/plots``):
a file's layer is its own entry in ORDER if it has one, else its package's.
"""

import ast
import pathlib

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "varigain"
# lower layers may not import the higher ones
ORDER = [
    "errors",
    "_numba_gc",
    "_numba_inline",
    "_numba_passes",
    "_numba_typing",
    "_numba_stamps",
    "_numba_setup",
    "_numerics",
    "bundles",
    "dynamics",
    "robots",
    "tasks",
    "jit",
    "control",
    "plant",
    "trajectories",
    "systems",
    "sim/settings",
    "sim/result",
    "sim/guards",
    "sim/flat",
    "sim/law_kernels",
    "sim/loop",
    "sim/forms",
    "sim/simulate",
    "sim/step",
    "sim/external",
    "peers",
    "sim/mujoco_plant",
    "sim",
    "design",
    "analysis",
    "output/files",
    "output/folders",
    "output/plots",
    "output/pictures",
    "output/replay",
    "output/html_report",
    "output",
    "scenario",
    "sweep",
    "app/wording",
    "app/side_by_side",
    "app/report",
    "app/checks",
    "app/background",
    "app/figures",
    "app/runner",
    "app/system_run",
    "app/system_design",
    "app/design_job",
    "app/auto_design",
    "app/view",
    "app/profiling",
    "app/cli",
    "app/entry",
    "app",
]
# a module may import only those before it in ORDER (control and plant are siblings)
SIBLINGS = {("control", "plant"), ("plant", "control")}
FORBIDDEN = {
    layer: set(ORDER[i + 1 :]) | {b for a, b in SIBLINGS if a == layer}
    for i, layer in enumerate(ORDER)
}


def _layer(parts):
    """The ORDER entry of a module given by its parts below varigain (("output", "plots"))."""
    parts = [p for p in parts if p != "__init__"]
    return "/".join(parts[:2]) if "/".join(parts[:2]) in ORDER else parts[0]


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            package = SRC.joinpath(*node.module.split(".")[1:])
            if node.module.startswith("varigain") and (
                package.is_dir() or node.module == "varigain"
            ):
                # from varigain.pkg import x: x is a module of pkg, or a name its face serves
                yield from (f"{node.module}.{a.name}" for a in node.names)
            else:
                yield node.module


def test_layers_and_matplotlib():
    files = list(SRC.rglob("*.py"))
    assert len(files) > 5
    for path in files:
        rel = path.relative_to(SRC)
        if rel.as_posix() == "__init__.py":
            continue
        layer = _layer(rel.with_suffix("").parts)
        assert layer in ORDER, f"{rel} is in no layer of ORDER"
        for name in _imports(path):
            if name.startswith("matplotlib"):
                assert layer == "output/plots", f"{rel} imports matplotlib"
            if name.startswith("varigain.") and name != "varigain.__version__":
                target = _layer(name.split(".")[1:])
                assert target not in FORBIDDEN[layer], f"{rel} imports {name}"


def test_the_layer_test_sees_both_import_forms_and_modules_in_packages(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text(
        "from varigain.app import cli\nimport varigain.app.runner\nfrom varigain.app.cli import main\n"
        "from varigain import scenario\n"
    )
    assert set(_imports(probe)) == {"varigain.app.cli", "varigain.app.runner", "varigain.scenario"}
    assert _layer(("output", "plots")) == "output/plots"
    assert _layer(("scenario", "build")) == "scenario"
    assert "app/cli" in FORBIDDEN["output/plots"] and "output/files" not in FORBIDDEN["sweep"]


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


def test_every_package_face_only_imports():
    """A package's ``__init__.py`` serves its modules' names and defines none of its own (the
    root's PEP 562 ``__getattr__``, which serves the API on first use, aside)."""
    faces = [p for p in SRC.rglob("__init__.py") if p.parent != SRC]
    assert len(faces) > 8
    for path in faces:
        defined = [n.name for n in ast.parse(path.read_text()).body
                   if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)]  # fmt: skip
        assert not defined, f"{path.relative_to(SRC)} defines {defined}"


def _reads_the_document(path):
    """Lines where ``path`` reads a value out of an Experiment's source document."""
    for node in ast.walk(ast.parse(path.read_text())):
        inner = node.value if isinstance(node, ast.Subscript) else None
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            inner = node.func.value if node.func.attr in ("get", "items", "keys") else None
        if isinstance(inner, ast.Attribute) and inner.attr in ("source", "document"):
            yield node.lineno


def test_nothing_after_the_build_reads_a_parameter_from_the_raw_document():
    """Below ``scenario/build`` everything is a typed field of the Experiment; its ``source``
    document only goes whole into what builds variants (overrides, a sweep's points)."""
    readers = {p.relative_to(SRC).as_posix(): list(_reads_the_document(p))
               for p in SRC.rglob("*.py") if p.relative_to(SRC).parts[0] != "scenario"}  # fmt: skip
    assert not {k: v for k, v in readers.items() if v}


def test_the_document_scan_sees_a_read(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text(
        "a = exp.source['robot']\nb = exp.document.get('design', {})\nf(exp.source)\n"
    )
    assert list(_reads_the_document(probe)) == [1, 2]


def test_the_api_served_on_first_use_is_what_the_type_checkers_see():
    """varigain's face names its API twice: in _API (at run time) and under TYPE_CHECKING (for
    mypy and the API page); both must give the same objects."""
    import importlib

    import varigain

    tree = ast.parse((SRC / "__init__.py").read_text())
    (block,) = [n for n in tree.body if isinstance(n, ast.If)
                and ast.unparse(n.test) == "TYPE_CHECKING"]  # fmt: skip
    typed = {a.name: node.module for node in block.body for a in node.names}
    assert set(typed) == set(varigain._API)
    for name, module in typed.items():
        assert getattr(varigain, name) is getattr(importlib.import_module(module), name), name


def test_the_robot_knows_no_task():
    """A task takes the robot (varigain.tasks); the chain holds no task, its frame or rows.

    The layer order already keeps robots/ from importing tasks/; this keeps the data out too.
    """
    from dataclasses import fields

    from varigain.robots import SerialChain

    named = [f.name for f in fields(SerialChain) if "task" in f.name]
    assert named == []
    assert not hasattr(SerialChain, "task")
    assert not any(hasattr(SerialChain, m) for m in ("inverse_kinematics", "operational_space"))
