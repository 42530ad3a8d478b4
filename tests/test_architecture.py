"""The import structure of rdc (docs/architecture.md): the engine below, the stage packages
above it in one order, over the formats they share, the pipelines' tables and drivers on
top, and no import circle through them.

Imports are read from the source with `ast`, not by importing: absolute (`rdc.x`) and
relative (`from . import x`) ones, at the top of a module and inside its functions (a lazy
import still makes a circle the day it runs).
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

STAGE_PACKAGES = (
    "rdc.media", "rdc.lidar", "rdc.sfm", "rdc.gt", "rdc.dataset", "rdc.report", "rdc.pipelines",
)  # fmt: skip
"""What the engine (`rdc.steps`) must not know: the packages its steps and reports live in."""

GUARDED = ("rdc.report", "rdc.pipelines", "rdc.steps")
"""No import cycle may go through a module of these."""

DRIVERS = ("rdc.pipelines.driver", "rdc.pipelines.main", "rdc.pipelines.pictures")
"""The code that runs the pipelines (the report must not import it)."""


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


@cache
def modules() -> dict[str, Path]:
    """Every module under `rdc/`, by dotted name (a package by its own name)."""
    found = {}
    for path in sorted((ROOT / "rdc").rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


def _package_of(module: str, path: Path) -> str:
    """The package a relative import in `module` is relative to."""
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def _resolve(name: str) -> str | None:
    """The rdc module `name` is, or is in (`rdc.steps.Step` -> `rdc.steps`)."""
    known = modules()
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


@cache
def imports(module: str) -> frozenset[str]:
    """The rdc modules `module` imports, anywhere in its source."""
    path = modules()[module]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                package = _package_of(module, path)
                for _ in range(node.level - 1):
                    package = package.rpartition(".")[0]
                base = f"{package}.{base}" if base else package
            # `from rdc.x import y`: y is a module of rdc.x or a name in it
            names = [f"{base}.{alias.name}" for alias in node.names] or [base]
        for name in names:
            target = _resolve(name)
            if target is not None and target != module:
                found.add(target)
    return frozenset(found)


def cycles() -> list[list[str]]:
    """The import cycles of rdc: its strongly connected modules (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        on_stack.add(module)
        for target in sorted(imports(module)):
            if target not in index:
                visit(target)
                low[module] = min(low[module], low[target])
            elif target in on_stack:
                low[module] = min(low[module], index[target])
        if low[module] == index[module]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == module:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for module in sorted(modules()):
        if module not in index:
            visit(module)
    return sorted(found)


def closure(module: str) -> set[str]:
    """What importing `module` may import, lazily included: its imports, theirs, and the
    packages above each (importing `rdc.a.b` runs `rdc/a/__init__.py` first)."""
    seen: set[str] = set()
    todo = [module]
    while todo:
        current = todo.pop()
        if current in seen:
            continue
        seen.add(current)
        todo.extend(imports(current))
        parent = current.rpartition(".")[0]
        if parent in modules():
            todo.append(parent)
    return seen - {module}


def test_the_import_reader_sees_every_kind_of_import() -> None:
    assert "rdc.fsutil" in imports("rdc.steps")  # absolute, `from rdc.fsutil import ...`
    assert "rdc.report.build" in imports("rdc.report")  # a package's own modules
    assert "rdc.report" in imports("rdc.pipelines.driver")  # inside a function
    assert len(modules()) > 100


def test_the_engine_knows_no_stage_package() -> None:
    """`rdc.steps` runs steps it is given: it imports none of the packages the steps or the
    pipelines live in, and names none of their functions
    (`"rdc.lidar.step:run_lidar_preparation"`)."""
    imported = sorted(m for m in imports("rdc.steps") if _within_any(m, STAGE_PACKAGES))
    assert imported == []
    path = modules()["rdc.steps"]
    named = sorted(
        node.value
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and re.fullmatch(r"rdc(\.\w+)+:\w+", node.value)
    )
    assert named == [], "step implementations belong in the pipelines' tables (rdc.pipelines)"


def _within_any(module: str, packages: tuple[str, ...]) -> bool:
    return any(_within(module, package) for package in packages)


def test_no_import_cycle_goes_through_the_engine_the_pipelines_or_the_report() -> None:
    found = cycles()
    guarded = [cycle for cycle in found if any(_within_any(m, GUARDED) for m in cycle)]
    assert guarded == [], f"import cycles of rdc: {found}"


def test_no_import_cycle_in_rdc() -> None:
    """None at all: the last one, the telemetry command (`rdc.cli.telemetry`) and the
    telemetry readers (`rdc.media.telemetry`, which ran the command), went with the
    readers' package."""
    assert cycles() == []
    assert "rdc.cli.telemetry" not in closure("rdc.media.telemetry.sources")


def _is_main_guard(node: ast.stmt) -> bool:
    """`if __name__ == "__main__":` at a module's top."""
    test = node.test if isinstance(node, ast.If) else None
    return (
        isinstance(test, ast.Compare)
        and isinstance(test.left, ast.Name)
        and test.left.id == "__name__"
        and any(isinstance(c, ast.Constant) and c.value == "__main__" for c in test.comparators)
    )


def test_the_command_lines_are_in_rdc_cli() -> None:
    """Every `python -m` command line of rdc is a module of `rdc.cli`, and the library
    imports none of them: no `__main__.py` or `if __name__ == "__main__"` elsewhere."""
    outside = sorted(
        module
        for module, path in modules().items()
        if not _within(module, "rdc.cli")
        and (
            path.name == "__main__.py"
            or any(_is_main_guard(node) for node in ast.parse(path.read_text()).body)
        )
    )
    assert outside == []
    assert any(
        _is_main_guard(n) for n in ast.parse(modules()["rdc.cli.telemetry"].read_text()).body
    )
    importers = {
        module: sorted(m for m in imports(module) if _within(m, "rdc.cli"))
        for module in modules()
        if not _within(module, "rdc.cli")
    }
    assert {module: found for module, found in importers.items() if found} == {}


def test_the_report_and_the_tables_do_not_reach_the_drivers() -> None:
    """The report reads the pipelines' tables (`rdc.pipelines.tables`), never the code that
    runs them; the tables import neither (they name their steps by dotted path)."""
    assert set(DRIVERS) <= set(modules())
    for module in [m for m in modules() if _within(m, "rdc.report")] + ["rdc.pipelines.tables"]:
        reached = sorted(m for m in closure(module) if m in DRIVERS)
        assert reached == [], (module, reached)
    assert not any(_within(m, "rdc.report") for m in closure("rdc.pipelines.tables"))


def test_only_the_scripts_import_the_drivers() -> None:
    """The drivers are on top: imported by the command-line scripts (`rdc.cli`), the demo
    and each other only. A stage that needs a pipeline's step imports its table."""
    callers = {
        module: sorted(m for m in imports(module) if m in DRIVERS)
        for module in modules()
        if not _within_any(module, ("rdc.cli", "rdc.demo", *DRIVERS))
    }
    assert {module: found for module, found in callers.items() if found} == {}


STEP_PACKAGES = ("rdc.media", "rdc.lidar", "rdc.sfm", "rdc.gt", "rdc.dataset")
"""The stage packages whose `step.py` holds steps' functions."""


def _may_import_the_engine(module: str) -> bool:
    """The engine itself, the pipelines (`rdc.pipelines.*`) and the steps' adapters
    (`rdc.<package>.step`)."""
    return (
        module == "rdc.steps"
        or _within(module, "rdc.pipelines")
        or any(module == f"{package}.step" for package in STEP_PACKAGES)
    )


def test_only_the_pipelines_and_the_steps_adapters_import_the_engine() -> None:
    """A stage's library takes paths and options, never a `Context`: it does not import
    `rdc.steps`, nor does the report or the ground (what they read of a run is in
    `rdc.markers`)."""
    importers = sorted(m for m in modules() if "rdc.steps" in imports(m))
    assert [m for m in importers if not _may_import_the_engine(m)] == []
    assert "rdc.steps" not in imports("rdc.markers")


def _function_name(pipeline: str, key: str, implementation: str) -> str:
    """What docs/architecture.md ("A step's code") names a step's function."""
    from rdc.pipelines import PIPELINE_STEPS

    if pipeline == "pictures":
        return "run_" + (key if key.startswith("new_pictures") else f"new_pictures_{key}")
    main = {step.key: step.implementation for step in PIPELINE_STEPS}
    if pipeline == "no_lidar" and key in main and main[key] != implementation:
        return f"run_no_lidar_{key}"
    return f"run_{key}"


def test_every_step_has_its_function_at_its_packages_step_py_named_for_its_key() -> None:
    """Step N's code is found in one predictable place: `rdc/<package>/step.py:run_<key>`
    (docs/architecture.md), a function that is there; and every `run_*` of a `step.py` is
    a step's."""
    from rdc.pipelines import PIPELINES

    named: set[str] = set()
    for pipeline in PIPELINES.values():
        for step in pipeline.steps:
            assert isinstance(step.implementation, str), (pipeline.name, step.number)
            module, _, function = step.implementation.partition(":")
            assert any(module == f"{package}.step" for package in STEP_PACKAGES), (
                pipeline.name,
                step.number,
                step.implementation,
            )
            assert function == _function_name(pipeline.name, step.key, step.implementation), (
                pipeline.name,
                step.number,
                step.implementation,
            )
            assert callable(step.resolve()), step.implementation
            assert step.function_path == f"{module.replace('.', '/')}.py:{function}"
            named.add(step.implementation)
    defined = {
        f"{package}.step:{node.name}"
        for package in STEP_PACKAGES
        for node in ast.parse(modules()[f"{package}.step"].read_text()).body
        if isinstance(node, ast.FunctionDef) and node.name.startswith("run_")
    }
    assert defined == named


def test_the_readme_names_every_steps_function() -> None:
    """From the README's step table a newcomer finds step N's code: each step's
    `rdc/<package>/step.py:run_<key>`, with a link to the file, or its function's name
    beside a link to its `step.py`."""
    from rdc.pipelines import MAIN, PIPELINES

    readme = (ROOT / "README.md").read_text()
    for step in MAIN.steps:
        path = step.function_path.partition(":")[0]
        assert f"[`{step.function_path}`]({path})" in readme, step.function_path
    for pipeline in PIPELINES.values():
        for step in pipeline.steps:
            path, _, function = step.function_path.partition(":")
            assert re.search(rf"[`:]{function}`", readme), step.function_path
            assert f"({path})" in readme, step.function_path


STAGE_ORDER = ("rdc.report", "rdc.dataset", "rdc.gt", "rdc.lidar", "rdc.sfm", "rdc.media")
"""The stage packages, top down (docs/architecture.md): each imports only those after it,
`rdc.formats` and the ground, none before it."""

FORMATS = "rdc.formats"
"""The files the stages hand each other, below every stage."""


def _floor(module: str) -> int | None:
    """The position of `module`'s stage package in `STAGE_ORDER` (0 on top), None outside."""
    return next((i for i, p in enumerate(STAGE_ORDER) if _within(module, p)), None)


def upward_imports() -> set[tuple[str, str]]:
    """(module, imported) for every import of a stage module from a stage before its own."""
    found = set()
    for module in modules():
        floor = _floor(module)
        for target in imports(module) if floor is not None else ():
            target_floor = _floor(target)
            if target_floor is not None and target_floor < floor:
                found.add((module, target))
    return found


def test_the_stage_packages_stand_in_one_downward_order() -> None:
    """The media, the sfm, the lidar, the gt, the dataset and the report import each other
    downwards only (`STAGE_ORDER`): what two stages share is a file, in `rdc.formats`, or an
    algorithm of the lower one. None goes up: a step whose work uses two stages has its
    adapter on the higher one (step 8's in `rdc.gt.step`, for its inspection images)."""
    assert set(STAGE_ORDER) <= set(modules())
    assert upward_imports() == set()
    assert ("rdc.gt.occluders", "rdc.lidar.normals") not in upward_imports()  # downwards
    assert not any(_within(m, "rdc.gt") for m in closure("rdc.lidar.step"))
    assert not any(_within(m, "rdc.sfm") for m in closure("rdc.media.new_pictures"))
    assert "rdc.gt.inspection" in closure("rdc.gt.step")  # step 8's inspection, lazily


def test_the_formats_import_no_stage() -> None:
    """`rdc.formats` is below every stage: its modules import, even lazily and through
    others, only the ground and each other; and every stage reads its files there."""
    above = (*STAGE_ORDER, "rdc.synthetic", "rdc.pipelines", "rdc.steps", "rdc.cli", "rdc.demo")
    formats = [m for m in modules() if _within(m, FORMATS)]
    assert len(formats) > 5
    for module in formats:
        reached = sorted(m for m in closure(module) if _within_any(m, above))
        assert reached == [], (module, reached)
    for package in STAGE_ORDER:
        users = {t for m in modules() if _within(m, package) for t in imports(m)}
        assert any(_within(t, FORMATS) for t in users), package
    documented = (ROOT / "docs" / "architecture.md").read_text()
    for module in (m for m in formats if m != FORMATS):
        assert f"`{module.rpartition('.')[2]}`" in documented, f"{module}: docs/architecture.md"
