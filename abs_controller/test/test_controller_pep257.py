"""pep257 (ament_pep257) over abs_controller's own files, with the docstring rules lint.cfg relaxes.

The ament_python template's test; ``lint_package`` (root conftest.py) makes the package folder
the working directory and gives the pydocstyle codes that lint.cfg ignores.
"""

import pytest
from ament_pep257.main import main


@pytest.mark.linter
@pytest.mark.pep257
@pytest.mark.unit
def test_pep257(lint_package):
    rc = main(argv=lint_package.pep257_argv)
    assert rc == 0, 'Found code style errors / warnings'
