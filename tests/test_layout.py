"""The architecture's rules (../shared/DESIGN.md "Data flow" and "Layout"), checked on the source itself.

- The leaf modules (`neo_flight.types`, `errors`, `geometry` and `config`) import nothing of ours but
  leaves. `neo_flight/config.py` is the config's face; the modules it is split into,
  `neo_flight/config_*.py` and the link-URL parser `neo_flight/link_url.py`, are leaves too, as are the
  modules `types` is split into (listed in TYPES_PARTS).
- Each part imports only the leaves, its own package and the third-party libraries DESIGN names.
- Only the composition root, `neo_flight/app/`, imports everything. Outside it, `neo_flight.app` is
  imported only by the console-script shim `neo_flight/cli.py`, and its wiring module by the simulator
  and the bench (they build their parts through it).
- `sim_sitl` is imported only by the composition root and the tests, and never reaches into the
  drivers' private names (a double written from the code it tests agrees with it by construction).
- No import cycles between modules (module-scope imports); no product file over 500 lines.
"""
import ast
import functools
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("neo_flight", "drivers", "controllers", "safety", "sim_sitl")
#: DESIGN's leaf modules: the vocabulary every part may import.
LEAF_FACES = ("neo_flight.types", "neo_flight.errors", "neo_flight.geometry", "neo_flight.config")
#: Modules `neo_flight.types` is split into (re-exported by it): leaves like their face.
TYPES_PARTS = ("neo_flight.image_types", "neo_flight.clock", "neo_flight.finite")
#: Third-party imports each part may make besides the standard library (DESIGN's "may import" column).
ALLOWED_THIRD_PARTY = {
    "controllers": {"numpy", "filterpy"},
    "safety": {"numpy"},
    "neo_flight.estimation": {"numpy"},
    "neo_flight.perception": {"numpy", "cv2", "onnxruntime", "onnx"},  # onnx: the tiny test graphs' builder
    "drivers": {"numpy", "pymavlink", "cv2", "av"},
    # the ground view: leaf modules plus the annotation it draws and the log format it reads
    "neo_flight.view": {"numpy", "cv2", "aiohttp"},
}
#: Modules of ours a part may import besides the leaves and its own package.
EXTRA_OWN = {"neo_flight.view": {"neo_flight.video", "neo_flight.recorder"}}
#: Outside neo_flight/app/, who may import which face of the composition root.
APP_IMPORTERS = {
    "neo_flight/cli.py": {"neo_flight.app.cli"},  # the console script `neo_flight.cli:main`
    "sim_sitl/": {"neo_flight.app", "neo_flight.app.wiring"},  # the simulator builds through the wiring
    "neo_flight/benchmarks/": {"neo_flight.app.wiring"},  # so does the bench
}
MAX_LINES = 500


def _leaves() -> set[str]:
    config_parts = {f"neo_flight.{p.stem}" for p in (ROOT / "neo_flight").glob("config_*.py")}
    parts = {m for m in TYPES_PARTS + ("neo_flight.link_url", "neo_flight.lazy_face") if _path(m).exists()}
    return set(LEAF_FACES) | config_parts | parts


def _path(module: str) -> Path:
    return ROOT / (module.replace(".", "/") + ".py")


@functools.lru_cache(maxsize=None)
def _imports(path: Path, module_scope: bool = False) -> frozenset[str]:
    """Absolute imports of a file (`from a.b import c` gives a.b and, where c is a module, a.b.c)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in (tree.body if module_scope else ast.walk(tree)):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names
                       if _path(f"{node.module}.{a.name}").exists()
                       or (ROOT / node.module.replace(".", "/") / a.name / "__init__.py").exists())
    return frozenset(out)


def _files(package: str) -> list[Path]:
    base = ROOT / package.replace(".", "/")
    return sorted(base.rglob("*.py")) if base.is_dir() else [base.with_suffix(".py")]


def _own(name: str) -> bool:
    return name.split(".")[0] in PACKAGES


def _stdlib() -> frozenset:
    return frozenset(sys.stdlib_module_names) | {"__future__"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_the_leaves_exist_and_config_is_one_of_them():
    leaves = _leaves()
    assert all(_path(m).exists() for m in LEAF_FACES)
    assert "neo_flight.config" in leaves and "neo_flight.config_fields" in leaves


def test_leaf_modules_import_no_other_module_of_ours():
    leaves = _leaves()
    bad = [f"{leaf} imports {name}" for leaf in sorted(leaves) for name in _imports(_path(leaf))
           if _own(name) and name not in leaves and name not in ("neo_flight",)]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", sorted(ALLOWED_THIRD_PARTY))
def test_package_imports_only_what_design_allows(package):
    leaves, bad = _leaves(), []
    for f in _files(package):
        for name in _imports(f):
            top = name.split(".")[0]
            if _own(name):
                if name in leaves or name == package or name.startswith(package + ".") \
                        or name in EXTRA_OWN.get(package, ()) or name == "neo_flight":
                    continue
                bad.append(f"{f.relative_to(ROOT)} imports {name}")
            elif top not in ALLOWED_THIRD_PARTY[package] and top not in _stdlib():
                bad.append(f"{f.relative_to(ROOT)} imports third-party {name}")
    assert not bad, "\n".join(bad)


def test_only_the_composition_root_imports_the_composition_root():
    bad = []
    for package in PACKAGES:
        for f in _files(package):
            rel = str(f.relative_to(ROOT))
            if rel.startswith("neo_flight/app/"):
                continue
            allowed = next((v for k, v in APP_IMPORTERS.items() if rel == k or rel.startswith(k)), set())
            bad += [f"{rel} imports {n}" for n in _imports(f)
                    if (n == "neo_flight.app" or n.startswith("neo_flight.app.")) and n not in allowed]
    assert not bad, "\n".join(bad)


def test_nothing_outside_the_composition_root_imports_sim_sitl():
    for package in ("neo_flight", "drivers", "controllers", "safety"):
        for f in _files(package):
            rel = str(f.relative_to(ROOT))
            if rel.startswith("neo_flight/app/"):
                continue
            for name in _imports(f):
                assert not name.startswith("sim_sitl"), f"{rel} imports {name}"


def test_the_simulator_takes_no_private_names_from_the_drivers():
    bad = []
    for f in _files("sim_sitl"):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("drivers"):
                bad += [f"{f.relative_to(ROOT)}: {node.module}.{a.name}" for a in node.names if a.name.startswith("_")]
    assert not bad, "\n".join(bad)


def test_view_extras_import_only_leaves():
    leaves = _leaves()
    for extra in set().union(*EXTRA_OWN.values()):
        for name in _imports(_path(extra)):
            if _own(name):
                assert name in leaves or name in EXTRA_OWN["neo_flight.view"], f"{extra} imports {name}"


def test_only_the_composition_root_wires_the_view():
    for package in PACKAGES:
        for f in _files(package):
            rel = str(f.relative_to(ROOT))
            if rel.startswith(("neo_flight/view/", "neo_flight/app/")):
                continue
            for name in _imports(f):
                assert not name.startswith("neo_flight.view"), f"{rel} imports {name}"


def _strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one module (iterative: deep graphs)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_no_import_cycles_between_modules():
    modules = {_module_name(f): f for p in PACKAGES for f in _files(p)}
    graph = {m: {n for n in _imports(f, module_scope=True) if n in modules and n != m} for m, f in modules.items()}
    cycles = _strongly_connected(graph)
    assert not cycles, "import cycles (module scope): " + "; ".join(" <-> ".join(c) for c in cycles)


def test_strongly_connected_finds_a_cycle():
    """The cycle check itself: a -> b -> c -> a is one component, d alone is none."""
    assert _strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_product_file_over_the_hard_limit():
    long = [f"{f.relative_to(ROOT)}: {n} lines" for p in PACKAGES for f in _files(p)
            if (n := len(f.read_text(encoding="utf-8").splitlines())) > MAX_LINES]
    assert not long, f"over {MAX_LINES} lines (split along a seam):\n" + "\n".join(long)
