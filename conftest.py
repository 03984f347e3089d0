"""What every test of the repository shares: the tier markers and the lint tests' setup.

pytest finds this file wherever it runs in the repository: the root pytest.ini makes the
repository root the rootdir (also when ``colcon test`` runs pytest inside a package folder), and
conftest.py files are collected from the rootdir down to the tests.  So the tests of tests/ and
of every package's test/ get the same rules without a copy in each folder.

Tiers: every test carries exactly one of the markers ``unit`` (starts no process and no rclpy
context), ``graph`` (starts node processes, a subprocess or an rclpy context) and ``slow``
(longer runs and benchmarks in miniature), registered in pytest.ini; collection fails naming
every test with none or more than one.

Lint: the lint tests of a package's test/ (``test_<package>_flake8.py`` and
``test_<package>_pep257.py``, the ament template) take the fixture ``lint_package``: it makes
the package folder the working directory and gives the arguments that point ament_flake8 and
ament_pep257 at lint.cfg (the repository's one lint configuration).
"""

from __future__ import annotations

import configparser
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

TIERS = ('unit', 'graph', 'slow')
REPO = Path(__file__).resolve().parent
LINT_CONFIG = REPO / 'lint.cfg'


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Fail the collection for every test without exactly one tier marker.

    tryfirst: before ``-m`` / ``-k`` deselect anything, so ``-m unit`` finds an unmarked graph
    test too."""
    wrong = []
    for item in items:
        tiers = sorted({mark.name for mark in item.iter_markers() if mark.name in TIERS})
        if len(tiers) != 1:
            wrong.append(f'  {item.nodeid}: {", ".join(tiers) if tiers else "no tier marker"}')
    if wrong:
        raise pytest.UsageError(
            f'{len(wrong)} test(s) without exactly one of the markers {", ".join(TIERS)} '
            '(see pytest.ini and conftest.py):\n' + '\n'.join(wrong))


@dataclass(frozen=True)
class LintPackage:
    """The package a lint test checks and the linters' arguments.

    Attributes:
        folder: the package's source folder (the one holding package.xml).
        flake8_argv: arguments of ``ament_flake8.main.main_with_errors``.
        pep257_argv: arguments of ``ament_pep257.main.main``.
    """

    folder: Path
    flake8_argv: list[str]
    pep257_argv: list[str]


def pep257_ignore(config: Path = LINT_CONFIG) -> list[str]:
    """The pydocstyle codes (D...) of lint.cfg's ``[flake8] extend-ignore``.

    One list for both linters: flake8-docstrings reports the same codes inside flake8."""
    parser = configparser.ConfigParser()
    if not parser.read(config):
        raise FileNotFoundError(config)
    codes = re.split(r'[,\s]+', parser['flake8']['extend-ignore'].strip())
    return [code for code in codes if code.startswith('D')]


@pytest.fixture
def lint_package(request, monkeypatch) -> LintPackage:
    """The package of the requesting test/ file, made the working directory (as colcon does).

    ament_flake8 skips the folders starting with ``.`` or ``_`` below the working directory, and
    both linters check ``.``: the package's own files, its test/ included."""
    folder = Path(request.path).resolve().parent.parent
    if not (folder / 'package.xml').is_file():
        raise pytest.UsageError(f'lint_package: {request.path} is not in a package\'s test/')
    monkeypatch.chdir(folder)
    return LintPackage(
        folder=folder,
        flake8_argv=['--config', str(LINT_CONFIG), '.'],
        pep257_argv=['.', '--ignore', *pep257_ignore()])
