"""The package layout keeps its promises: the core never reaches the host layer,
old module paths still work, and importing the package is cheap."""

import ast
import os
import pkgutil
import subprocess
import sys

import pytest

import meshlab_spectral

PKG = os.path.dirname(meshlab_spectral.__file__)


def _core_modules():
    return sorted(m.name for m in pkgutil.iter_modules([os.path.join(PKG, "core")]))


def test_every_core_module_imports_with_pymeshlab_unimportable():
    # sys.modules[name] = None makes "import pymeshlab" raise ImportError.
    mods = ", ".join(f"'meshlab_spectral.core.{m}'" for m in _core_modules())
    code = ("import sys, importlib\n"
            "sys.modules['pymeshlab'] = None\n"
            f"for m in [{mods}]:\n"
            "    importlib.import_module(m)\n"
            "import meshlab_spectral.evaluation.metrics\n"
            "print(len([m for m in sys.modules if m.startswith('meshlab_spectral.core.')]))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout) == len(_core_modules()) >= 10


def test_no_import_arrow_runs_from_the_core_to_another_room():
    # Static check, including imports inside functions: core modules import only
    # the standard library, numpy, scipy, each other and meshlab_spectral.errors.
    allowed_third_party = {"numpy", "scipy", "pyamg", "threadpoolctl"}
    for name in _core_modules():
        path = os.path.join(PKG, "core", name + ".py")
        tree = ast.parse(open(path).read(), path)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                if node.level == 1:
                    continue  # a sibling core module
                if node.level == 2:
                    assert node.module in ("errors", "_types"), f"{name}: from ..{node.module}"
                    continue
                top = (node.module or "").split(".")[0]
            elif isinstance(node, ast.Import):
                top = node.names[0].name.split(".")[0]
            else:
                continue
            assert top != "meshlab_spectral", f"{name} imports {top} absolutely"
            assert top in allowed_third_party or top in sys.stdlib_module_names or top == "__future__", \
                f"core/{name}.py imports {top}"


def test_no_aliases_for_a_layout_that_was_never_released():
    # The flat layout (meshlab_spectral.mlx, .fileio, ...) was never released: one path per module.
    import importlib

    for old in ("mlx", "fileio", "meshlab_filter", "synthetic", "parallel", "render"):
        with pytest.raises(ModuleNotFoundError):
            importlib.import_module(f"meshlab_spectral.{old}")
    assert not hasattr(meshlab_spectral, "MOVED_MODULES")


def test_import_is_lazy_and_dir_lists_the_public_api():
    code = ("import sys, meshlab_spectral as m\n"
            "print('pymeshlab' in sys.modules, 'scipy' in sys.modules, 'apply' in dir(m))\n"
            "m.segment\n"
            "print('scipy' in sys.modules, 'pymeshlab' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False", "True", "True", "False"]
    for name in meshlab_spectral.__all__:
        assert getattr(meshlab_spectral, name) is not None


def test_every_folder_says_what_lives_there():
    for room in ("core", "meshlab", "runs", "views", "evaluation"):
        doc = ast.get_docstring(ast.parse(open(os.path.join(PKG, room, "__init__.py")).read()))
        assert doc and "import" in doc, room


def test_public_api_is_annotated_and_the_annotations_resolve():
    # Every parameter and return of the public calls carries a type hint, and
    # each hint names something real (they are strings until resolved here).
    import inspect
    import typing

    import pymeshlab

    from meshlab_spectral import _types
    from meshlab_spectral.core import repair, segmentation
    from meshlab_spectral.evaluation import metrics
    from meshlab_spectral.meshlab import filter as mfilter
    from meshlab_spectral.meshlab import mlx

    calls = [meshlab_spectral.segment, meshlab_spectral.apply, meshlab_spectral.segment_meshset,
             meshlab_spectral.principal_curvatures, segmentation.segment_prepared,
             repair.prepare_mesh, mlx.load_script, mlx.run_script, mlx.parse_script,
             mlx.segment_filter_xml, mlx.compose, metrics.rand_index_error,
             metrics.consistency_error, metrics.npri, meshlab_spectral.Segmentation.labels_at,
             meshlab_spectral.Segmentation.tree, mfilter.palette]
    for f in calls:
        mod = inspect.getmodule(f)
        ns = {**vars(_types), **vars(mod), "pymeshlab": pymeshlab}
        hints = typing.get_type_hints(f, globalns=ns)
        params = [p for p in inspect.signature(f).parameters.values()
                  if p.name != "self" and p.kind is not p.VAR_KEYWORD]
        missing = [p.name for p in params if p.name not in hints]
        assert not missing and "return" in hints, (f.__qualname__, missing)


def test_the_package_says_it_is_typed():
    import importlib.resources

    assert importlib.resources.files("meshlab_spectral").joinpath("py.typed").is_file()
    # The project file of the checkout these tests belong to (PKG may be an installed wheel).
    toml = open(os.path.join(os.path.dirname(__file__), "..", "pyproject.toml")).read()
    assert '"py.typed"' in toml


def test_the_command_line_parser_is_built_without_numpy_or_pymeshlab():
    # --version and --help used to load numpy (the curvature module, for its method names)
    # and every package's metadata: a third of a second before anything was asked.
    code = ("import sys\n"
            "from meshlab_spectral import cli\n"
            "cli._build_parser()\n"
            "print(sorted(m for m in ('numpy', 'scipy', 'pymeshlab', 'importlib.metadata') "
            "if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def _import_graph():
    """Module -> modules of the package it imports (module level and inside functions)."""
    mods = {}
    for root, _, files in os.walk(PKG):
        for fn in files:
            if fn.endswith(".py"):
                rel = os.path.relpath(os.path.join(root, fn), os.path.dirname(PKG))[:-3]
                name = rel.replace(os.sep, ".").removesuffix(".__init__")
                mods[name] = os.path.join(root, fn)
    graph = {m: set() for m in mods}
    for mod, path in mods.items():
        for node in ast.walk(ast.parse(open(path, encoding="utf-8").read())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = mod.split(".")
                    if not path.endswith("__init__.py"):
                        base = base[:-1]
                    base = base[:len(base) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                names = [target] + [f"{target}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for t in names:
                if t in mods and t != mod and not mod.startswith(t + "."):
                    graph[mod].add(t)
    return graph


def test_no_import_circle_in_the_package():
    # Circles there were: meshlab/io -> native -> mlx -> filter -> io (the lowest pymeshlab
    # accessor also registered the MeshSet method) and core/mesh_checks <-> repair.
    graph = _import_graph()
    assert "meshlab_spectral.meshlab.io" in graph and len(graph) > 30
    state = {}

    def visit(m, path):
        state[m] = "open"
        for t in sorted(graph[m]):
            if state.get(t) == "open":
                raise AssertionError("import circle: " + " -> ".join(path + [m, t]))
            if t not in state:
                visit(t, path + [m])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


def test_the_meshset_method_is_there_whichever_is_imported_first():
    for order in ("import meshlab_spectral, pymeshlab", "import pymeshlab, meshlab_spectral"):
        code = (f"{order}\n"
                "print(hasattr(pymeshlab.MeshSet, "
                "'compute_segmentation_by_spectral_shape_index_per_face'))\n")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert out.stdout.strip() == "True", (order, out.stderr)


#: Floors of the package, lowest first: a module imports only its own floor and lower ones.
FLOORS = {"errors": 0, "_types": 0, "isolation": 0, "testing": 0, "core": 1, "meshlab": 2, "runs": 3,
          "views": 3, "evaluation": 3, "cli": 4, "__main__": 5}


def test_imports_run_only_down_the_floors():
    # meshlab/curvature.py imported runs.pool (a crash-isolating runner one floor higher).
    graph = _import_graph()
    up = []
    for mod, targets in graph.items():
        parts = mod.split(".")
        if len(parts) < 2:
            continue  # the package's own __init__ (lazy public names) sits on top
        assert parts[1] in FLOORS, f"{mod}: a room without a floor"
        for t in targets:
            if FLOORS[t.split(".")[1]] > FLOORS[parts[1]]:
                up.append(f"{mod} -> {t}")
    assert up == []


@pytest.mark.skipif(os.environ.get("MESHLAB_SPECTRAL_INSTALLED") != "1",
                    reason="only when testing an installed wheel (.ci/run)")
def test_the_tests_run_on_the_installed_package_not_the_source_tree():
    import meshlab_spectral

    source = os.path.realpath(os.path.join(os.path.dirname(__file__), "..", "meshlab_spectral"))
    here = os.path.realpath(os.path.dirname(meshlab_spectral.__file__))
    assert here != source and "site-packages" in here
    # Package data came with the wheel.
    assert os.path.isfile(os.path.join(here, "data", "human.ply"))
    assert os.path.isfile(os.path.join(here, "py.typed"))



def test_no_file_above_450_lines_and_no_function_above_100():
    # cli.py and mlx.py had grown past 800 lines each, with a 160-line parser builder.
    too_long, long_functions = [], []
    for root, _, files in os.walk(PKG):
        for fn in files:
            if not fn.endswith(".py"):
                continue
            path = os.path.join(root, fn)
            text = open(path, encoding="utf-8").read()
            if text.count("\n") > 450:
                too_long.append(os.path.relpath(path, PKG))
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) \
                        and node.end_lineno - node.lineno + 1 > 100:
                    long_functions.append(f"{os.path.relpath(path, PKG)}:{node.name}")
    assert not too_long and not long_functions, (too_long, long_functions)
