"""Every package.xml declares exactly what its package's code imports (exec_depend), and what its
tests import beyond that (test_depend): read from the code with ast, not from a list kept by hand.

A package's tests are the files of its own test/ folder (what colcon test runs: its unit tests
and its flake8 / pep257 tests), plus the files of tests/ named after it (test_plant_*.py belong
to abs_plant, ...; see TEST_FILES), except those that import abs_stack: they run the cores
through the stack's library, so they are abs_stack's, as is every other file of tests/.  Imports
of the shared tests/support package and of pytest's conftest are not a package's; a test
dependency that CMakeLists.txt finds (ament_cmake_pytest) is one without an import.
"""

from __future__ import annotations

import ast
import functools
import re
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
#: package -> its source folder (package.xml there) and its Python code.
PACKAGES = {
    "abs_msgs": (REPO / "abs_msgs", [REPO / "abs_msgs" / "python"]),
    "abs_plant": (REPO / "abs_plant", [REPO / "abs_plant" / "abs_plant"]),
    "abs_estimator": (REPO / "abs_estimator", [REPO / "abs_estimator" / "abs_estimator"]),
    "abs_mapping": (REPO / "abs_mapping", [REPO / "abs_mapping" / "abs_mapping"]),
    "abs_controller": (REPO / "abs_controller", [REPO / "abs_controller" / "abs_controller"]),
    "abs_stack": (REPO / "scripts" / "abs_stack", [REPO / "scripts" / "abs_stack" / "abs_stack"]),
}
#: Test files of each package in tests/ (glob patterns), besides those of its test/ folder.
TEST_FILES = {
    "abs_msgs": ["test_messages_*.py", "test_signal_stop.py"],
    "abs_plant": ["test_plant_*.py"],
    "abs_estimator": ["test_estimator_*.py"],
    "abs_mapping": ["test_mapping_*.py"],
    "abs_controller": ["test_controller_*.py"],
}
#: The package every other test file belongs to.
TOP_PACKAGE = "abs_stack"
#: Python modules that are not the dependency of their name: module -> package key.
MODULE_KEYS = {
    "abs_graph": "abs_msgs",  # installed by abs_msgs next to abs_msgs.msg
    "numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
    "numba": "python3-numba", "matplotlib": "python3-matplotlib", "tqdm": "python3-tqdm",
    "rosbags": "python3-rosbags", "mcap": "python3-mcap", "mcap_ros2": "python3-mcap-ros2-support",
    "hypothesis": "python3-hypothesis",
    "pytest": "python3-pytest",
}
IGNORED = {"support", "conftest"}


def imported_modules(paths: list[Path]) -> set[str]:
    """Top-level names of every absolute import in the .py files under ``paths``."""
    files = [f for p in paths for f in ([p] if p.is_file() else p.rglob("*.py"))]
    return set().union(*(_file_imports(path) for path in files))


@functools.lru_cache(maxsize=None)
def _file_imports(path: Path) -> frozenset[str]:
    modules = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            modules.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            modules.add(node.module.split(".")[0])
    return frozenset(modules)


def dependency_keys(modules: set[str], own: str) -> set[str]:
    """The package keys of ``modules``: the standard library, the package itself and the test
    support package left out."""
    keys = set()
    for module in modules - set(sys.stdlib_module_names) - IGNORED - {"__future__"}:
        key = MODULE_KEYS.get(module, module)
        if key != own:
            keys.add(key)
    return keys


def interface_dependencies(folder: Path) -> set[str]:
    """What the generated code of the .msg files under ``folder`` needs at run time: the
    packages of their field types and the rosidl runtime (none without .msg files)."""
    packages = set()
    for path in folder.rglob("*.msg"):
        packages.update(re.findall(r"^\s*(\w+)/\w+", path.read_text(), flags=re.M))
    return packages | {"rosidl_default_runtime"} if packages or any(folder.rglob("*.msg")) \
        else set()


def declared(package: str, tag: str) -> set[str]:
    root = ElementTree.parse(PACKAGES[package][0] / "package.xml").getroot()
    return {element.text.strip() for element in root.iter(tag)} | \
        {element.text.strip() for element in root.iter("depend")}


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_exec_depends_are_exactly_the_imports(package):
    imports = dependency_keys(imported_modules(PACKAGES[package][1]), package) | \
        interface_dependencies(PACKAGES[package][0])
    exec_depends = declared(package, "exec_depend")
    assert imports - exec_depends == set(), f"{package} imports them but does not declare them"
    assert exec_depends - imports == set(), f"{package} declares them but imports none of them"


def own_test_folder_files(package: str) -> list[Path]:
    """The test files in ``package``'s own test/ folder."""
    return sorted((PACKAGES[package][0] / "test").glob("test_*.py"))


def owned_test_files(package: str) -> list[Path]:
    """The test files of ``package`` (see the module docstring)."""
    every = sorted((REPO / "tests").glob("test_*.py"))
    owner = {}
    for path in every:
        name_owner = next((p for p, patterns in TEST_FILES.items()
                           if any(path.match(pattern) for pattern in patterns)), TOP_PACKAGE)
        owner[path] = TOP_PACKAGE if TOP_PACKAGE in imported_modules([path]) else name_owner
    return own_test_folder_files(package) + [path for path in every if owner[path] == package]


def cmake_packages(folder: Path) -> set[str]:
    """The packages the CMakeLists.txt in ``folder`` finds (none without one)."""
    path = folder / "CMakeLists.txt"
    return set(re.findall(r"find_package\((\w+)", path.read_text())) if path.exists() else set()


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_test_depends_are_exactly_the_tests_imports(package):
    paths = owned_test_files(package)
    assert paths, f"no test file of {package}"
    imports = dependency_keys(imported_modules(paths), package)
    runtime = declared(package, "exec_depend")
    test_depends = declared(package, "test_depend") - runtime
    assert imports - runtime - test_depends == set(), \
        f"tests of {package} import them but its package.xml declares them nowhere"
    assert test_depends - imports - cmake_packages(PACKAGES[package][0]) == set(), \
        f"{package} test_depends on them but no test imports them"


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_each_package_runs_its_lint_tests(package):
    """colcon test runs a package's test/: it holds the flake8 and pep257 tests, and none of its
    files imports abs_stack (a test through the stack's library belongs in tests/)."""
    names = {path.name for path in own_test_folder_files(package)}
    short = package.removeprefix("abs_")
    assert {f"test_{short}_flake8.py", f"test_{short}_pep257.py"} <= names
    if package != TOP_PACKAGE:
        assert [path.name for path in own_test_folder_files(package)
                if TOP_PACKAGE in imported_modules([path])] == []


def test_the_dependency_check_sees_a_missing_declaration(tmp_path):
    """The check is not vacuous: a module that imports scipy needs python3-scipy."""
    module = tmp_path / "core.py"
    module.write_text("import math\nfrom scipy.linalg import expm\nimport abs_graph.topology\n")
    assert dependency_keys(imported_modules([module]), "abs_x") == {"python3-scipy", "abs_msgs"}
