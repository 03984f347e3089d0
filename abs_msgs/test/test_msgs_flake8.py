"""flake8 (ament_flake8) over abs_msgs's own files, configured by the repository's lint.cfg.

The ament_python template's test; ``lint_package`` (root conftest.py) makes the package folder
the working directory and points ament_flake8 at lint.cfg.
"""

import pytest
from ament_flake8.main import main_with_errors


@pytest.mark.flake8
@pytest.mark.linter
@pytest.mark.unit
def test_flake8(lint_package):
    rc, errors = main_with_errors(argv=lint_package.flake8_argv)
    assert rc == 0, \
        'Found %d code style errors / warnings:\n' % len(errors) + \
        '\n'.join(errors)
