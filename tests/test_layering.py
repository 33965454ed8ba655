"""The package's layers, read from its source: every ``uam_drake`` import
(lazy ones inside functions included) points down, and the folders form a
DAG.

- bottom: contract, model, geometry, errors, logfile, meshcat_server,
  signal_log, leaf_system, linalg, seeded_noise, plot_style;
- pieces: plant (the simulated plant), sensors (simulated sensors),
  vision (perception), control, hardware (drivers and the hardware
  station), recording (run.mcap and its ROS 2 bag; it imports only the
  bottom); each takes its own configuration types, in its ``config``
  module (which imports only the bottom, other ``config`` modules and its
  own folder), and never reads the scenario;
- configuration: scenario (it aggregates the pieces' configuration types);
- assembly: the builders that wire pieces into diagrams from a scenario;
- applications: mission, free_camera, deploy, sitl (and log_columns, the
  column names their logs share);
- top: cli, analysis (the library never imports them).

The deprecated alias modules of :data:`ALIASES` keep old import paths
working; each only re-exports, nothing in the library imports one, and
they are left out of the layer rules.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "uam_drake"

APPLICATIONS = ("mission", "free_camera", "deploy", "sitl", "log_columns")
# What no piece imports: the scenario, the assembly and the applications.
ABOVE_PIECES = ("scenario", "assembly") + APPLICATIONS
# (importer prefix, forbidden prefixes)
RULES = [
    ("hardware", ("plant", "control", "sensors") + ABOVE_PIECES),
    ("plant", ("control", "hardware") + ABOVE_PIECES),
    ("control", ("plant", "hardware", "sensors") + ABOVE_PIECES),
    ("vision", ("control", "plant", "hardware", "sensors") + ABOVE_PIECES),
    ("sensors", ("control", "hardware", "plant") + ABOVE_PIECES),
    ("recording", ("plant", "control", "hardware", "sensors", "vision")
     + ABOVE_PIECES),
    ("scenario", ("assembly",) + APPLICATIONS),
    ("assembly", APPLICATIONS),
]
BOTTOM = ("contract", "model", "geometry", "errors", "logfile",
          "meshcat_server", "signal_log", "leaf_system", "linalg",
          "seeded_noise", "plot_style")
# Old import paths, each now a module that only re-exports its names from
# their new home.
ALIASES = ("uam_drake.plant.station", "uam_drake.hardware.station",
           "uam_drake.sensors.feature_sources",
           "uam_drake.sensors.seeded_noise", "uam_drake.free_camera.config",
           "uam_drake.control.mission", "uam_drake.plant.aerodynamics",
           "uam_drake.control.controller_config")
TOP = ("cli", "analysis")
CONFIG = ("config", "controller_config", "task_priority_config",
          "supervisor_config")


def _modules(package: Path) -> dict:
    modules = {}
    for path in package.rglob("*.py"):
        parts = path.relative_to(package.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def ImportGraph(package: Path = PACKAGE) -> dict:
    """{module: set of uam_drake modules it imports} (absolute and relative
    imports, at any depth of the source)."""
    modules = _modules(package)
    graph = {name: set() for name in modules}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = name.split(".")[:None if is_package else -1]
                    parts = parts[:len(parts) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for target in targets:
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                if target and target not in (name, "uam_drake"):
                    graph[name].add(target)
    return graph


def Cycles(graph: dict) -> list:
    """The strongly connected components with more than one module."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def Breaks(graph: dict) -> list:
    """(importer, imported, rule) of every import that points the wrong
    way (the alias modules' own imports left out)."""
    out = []
    for a, targets in sorted(graph.items()):
        if a in ALIASES:
            continue
        la = _layer(a)
        for b in sorted(targets):
            lb = _layer(b)
            for src, forbidden in RULES:
                if la == src and lb in forbidden:
                    out.append((a, b, f"{src}/ must not import {lb}/"))
            if la in BOTTOM and lb not in BOTTOM:
                out.append((a, b, "the bottom imports only the bottom"))
            if lb in TOP and la not in TOP:
                out.append((a, b, "the library never imports cli or "
                                  "analysis"))
    return out


def ConfigBreaks(graph: dict) -> list:
    """(importer, imported) of every import of a layer's configuration
    module that is neither the bottom, another configuration module nor its
    own layer."""
    out = []
    for a, targets in sorted(graph.items()):
        if a.split(".")[-1] not in CONFIG or _layer(a) in BOTTOM:
            continue
        for b in sorted(targets):
            if not (_layer(b) in BOTTOM or b.split(".")[-1] in CONFIG
                    or _layer(b) == _layer(a)):
                out.append((a, b))
    return out


def test_configuration_modules_import_only_the_bottom_and_configuration():
    graph = ImportGraph()
    assert "uam_drake.plant.config" in graph
    assert ConfigBreaks(graph) == []


def test_the_package_has_no_import_cycle():
    assert Cycles(ImportGraph()) == []


def FolderGraph(graph: dict) -> dict:
    """{folder: set of folders it imports}: the module graph one level up,
    each sub-package of uam_drake a node and each top-level module
    (scenario, cli, …) a node of its own; imports inside a folder and the
    alias modules left out."""
    def folder(module):
        return _layer(module) or module

    out = {}
    for module, imports in graph.items():
        if module in ALIASES:
            continue
        out.setdefault(folder(module), set()).update(
            folder(m) for m in imports if folder(m) != folder(module))
    for imports in list(out.values()):
        for f in imports:
            out.setdefault(f, set())
    return out


def test_the_folders_form_a_dag():
    assert Cycles(FolderGraph(ImportGraph())) == []


def test_the_pieces_never_read_the_scenario():
    graph = ImportGraph()
    readers = sorted(a for a, targets in graph.items()
                     if "uam_drake.scenario" in targets and a not in ALIASES)
    assert readers and all(
        _layer(a) in ("assembly", "scenario", "cli", "analysis")
        + APPLICATIONS for a in readers), readers


def test_alias_modules_only_re_export_and_nothing_imports_them():
    """An alias module's body is its docstring and imports; no module of
    the package (other than another alias) imports one."""
    modules = _modules(PACKAGE)
    for name in ALIASES:
        body = ast.parse(modules[name].read_text()).body
        assert isinstance(body[0], ast.Expr) and "Deprecated alias" in (
            body[0].value.value), name
        assert all(isinstance(node, (ast.Import, ast.ImportFrom))
                   for node in body[1:]), name
    graph = ImportGraph()
    assert [(a, b) for a, targets in sorted(graph.items())
            if a not in ALIASES for b in sorted(targets)
            if b in ALIASES] == []


def test_the_folder_graph_finds_a_two_folder_loop():
    """The folder check itself, on a made-up graph: a loop between two
    folders through different modules is a cycle; imports inside one
    folder are not."""
    graph = {"uam_drake.a.x": {"uam_drake.b.y", "uam_drake.a.z"},
             "uam_drake.a.z": {"uam_drake.a.x"},
             "uam_drake.b.y": set(), "uam_drake.b.w": {"uam_drake.a.z"},
             "uam_drake.top": {"uam_drake.a.x"}}
    assert FolderGraph(graph) == {"a": {"b"}, "b": {"a"},
                                  "top": {"a"}}
    assert Cycles(FolderGraph(graph)) == [["a", "b"]]


def test_every_import_points_down():
    assert Breaks(ImportGraph()) == []


def test_deploy_is_not_inside_hardware():
    assert not (PACKAGE / "hardware" / "deploy.py").exists()
    assert (PACKAGE / "deploy" / "deploy.py").exists()


@pytest.mark.parametrize("source, expected", [
    ("from uam_drake.control.mission import LANDED\n",
     ("uam_drake.hardware.x", "uam_drake.control.mission")),
    ("def f():\n    from ..plant import uam_plant\n",
     ("uam_drake.hardware.x", "uam_drake.plant.uam_plant")),
])
def test_the_checks_see_lazy_and_relative_imports(tmp_path, source,
                                                  expected):
    """The checker itself: a lazy or relative import from hardware/ into
    control/ or plant/ is found, and a two-module cycle is one."""
    package = tmp_path / "uam_drake"
    for folder in ("hardware", "control", "plant"):
        (package / folder).mkdir(parents=True)
        (package / folder / "__init__.py").write_text("")
    (package / "__init__.py").write_text("")
    (package / "hardware" / "x.py").write_text(source)
    (package / "control" / "mission.py").write_text(
        "from uam_drake.hardware import x\n")
    (package / "plant" / "uam_plant.py").write_text("")
    graph = ImportGraph(package)
    a, b = expected
    assert b in graph[a]
    assert any(x == a and y == b for x, y, _ in Breaks(graph))
    if b == "uam_drake.control.mission":
        assert Cycles(graph) == [sorted([a, b])]
