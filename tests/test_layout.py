"""Imports run one way (docs/architecture.md): core imports no stage, a stage imports only core and
itself, the CLI, batch conversion, views and the pipeline sit on top. Every import counts, the
ones inside functions too."""

import ast
from pathlib import Path

ROOT = Path(__file__).parents[1]
PACKAGES = ("umi2robot", "slam", "retarget", "cotrain")
STAGES = ("slam", "retarget", "cotrain")
# umi2robot's core modules (prefixes: a package names all its modules); the rest of umi2robot is top
CORE = ("umi2robot.geometry", "umi2robot.fisheye", "umi2robot.embodiment", "umi2robot.robot_model",
        "umi2robot.collision", "umi2robot.session", "umi2robot.trajectory", "umi2robot.video", "umi2robot.episodes",
        "umi2robot.outputs", "umi2robot.processes", "umi2robot.gopro", "umi2robot.umi_files", "umi2robot.urdf_builder",
        "umi2robot.config_files", "umi2robot.dataset", "umi2robot.assets")


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
    return {m for m in found if m.split(".")[0] in PACKAGES}


def layer(module: str) -> str:
    top = module.split(".")[0]
    if top in STAGES:
        return top
    if module == "umi2robot" or any(module == c or module.startswith(c + ".") for c in CORE):
        return "core"
    return "top"


def test_layer_names_modules_as_the_architecture_doc_does():
    assert layer("umi2robot.dataset.reader") == "core" and layer("umi2robot.geometry") == "core"
    assert layer("umi2robot.cli") == "top" and layer("umi2robot.convert.job") == "top"
    assert layer("umi2robot.datasets") == "top"  # a prefix is a whole name, not the start of one
    assert layer("slam.pipeline") == "slam"


def test_imports_run_one_way():
    wrong = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            here = _module(path)
            for target in sorted(_imports(path)):
                mine, theirs = layer(here), layer(target)
                allowed = {"core": {"core"}, "top": {"core", "top", *STAGES}}.get(mine, {"core", mine})
                if theirs not in allowed:
                    wrong.append(f"{here} ({mine}) imports {target} ({theirs})")
    assert not wrong, "\n".join(wrong)


def test_the_check_sees_an_import_inside_a_function(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from slam.pipeline import run_slam\n    import retarget.solver\n")
    assert _imports(module) == {"slam.pipeline", "retarget.solver"}
