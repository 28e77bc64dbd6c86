"""The architecture's import rules (DESIGN.md "Layout"), checked on the source itself."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Leaf modules of neo_flight that every package may import (they import nothing of ours but each other).
LEAF = {"neo_flight.types", "neo_flight.errors", "neo_flight.config", "neo_flight.geometry",
        "neo_flight.config_fields", "neo_flight.config_timing", "neo_flight.config_loading",  # parts of config
        "neo_flight.config_checks", "neo_flight.link_url"}  # config's checks and its link-URL parser (issue 16)
ALLOWED_THIRD_PARTY = {
    "controllers": {"numpy", "filterpy"},
    "safety": {"numpy"},
    "neo_flight.estimation": {"numpy"},
    "drivers": {"numpy", "pymavlink", "cv2", "av"},
    # the ground view: leaf modules plus the annotation it draws and the log format it reads
    "neo_flight.view": {"numpy", "cv2", "aiohttp"},
}
#: Modules of ours a package may import besides the leaves (the view's annotation and log format,
#: which import only leaves themselves).
EXTRA_OWN = {"neo_flight.view": {"neo_flight.video", "neo_flight.recorder"}}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def _files(package: str):
    return sorted((ROOT / package.replace(".", "/")).rglob("*.py"))


def _own(name: str) -> bool:
    return name.split(".")[0] in {"neo_flight", "drivers", "controllers", "safety", "sim_sitl"}


@pytest.mark.parametrize("package", sorted(ALLOWED_THIRD_PARTY))
def test_package_imports_only_what_design_allows(package):
    bad = []
    for f in _files(package):
        for name in _imports(f):
            top = name.split(".")[0]
            if _own(name):
                if name in LEAF or name.startswith(package) or name in EXTRA_OWN.get(package, ()):
                    continue
                if package == "drivers" and top == "drivers":
                    continue
                bad.append(f"{f.relative_to(ROOT)} imports {name}")
            elif top in ALLOWED_THIRD_PARTY[package]:
                continue
            elif top in _stdlib():
                continue
            else:
                bad.append(f"{f.relative_to(ROOT)} imports third-party {name}")
    assert not bad, "\n".join(bad)


def test_leaf_modules_import_no_other_package_of_ours():
    for leaf in LEAF:
        path = ROOT / (leaf.replace(".", "/") + ".py")
        for name in _imports(path):
            if _own(name):
                assert name in LEAF, f"{leaf} imports {name}"


def test_nothing_outside_wiring_imports_sim_sitl():
    for package in ("neo_flight", "drivers", "controllers", "safety"):
        for f in _files(package):
            rel = str(f.relative_to(ROOT))
            if rel.startswith("neo_flight/app/"):
                continue
            for name in _imports(f):
                assert not name.startswith("sim_sitl"), f"{rel} imports {name}"


def _stdlib() -> frozenset:
    import sys

    return frozenset(sys.stdlib_module_names) | {"__future__"}


def test_view_extras_import_only_leaves():
    for extra in set().union(*EXTRA_OWN.values()):
        path = ROOT / (extra.replace(".", "/") + ".py")
        for name in _imports(path):
            if _own(name):
                assert name in LEAF or name in EXTRA_OWN["neo_flight.view"], f"{extra} imports {name}"


def test_only_the_composition_root_wires_the_view():
    for package in ("neo_flight", "drivers", "controllers", "safety", "sim_sitl"):
        for f in _files(package):
            rel = str(f.relative_to(ROOT))
            if rel.startswith(("neo_flight/view/", "neo_flight/app/")):
                continue
            for name in _imports(f):
                assert not name.startswith("neo_flight.view"), f"{rel} imports {name}"
