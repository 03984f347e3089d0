"""scripts/setup.sh fails cleanly: missing tools are named, a failed pip install writes no stamp.

No network: the pip test installs from no index at all (PIP_NO_INDEX=1, no config, no
find-links), into a throw-away venv, so it fails at once without touching .venv/.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from support.ros_harness import REPO

pytestmark = pytest.mark.graph

SETUP = REPO / 'scripts' / 'setup.sh'
# What setup.sh --check-tools runs besides the tools it checks.
_SHELL_TOOLS = ['dirname', 'mkdir', 'cut', 'paste', 'sed', 'sort', 'id', 'cat']


def _bin_dir(tmp_path: Path, without=(), broken_python=False) -> Path:
    """A PATH directory with the shell tools, cmake, g++ and python3.11, minus `without`."""
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    for tool in _SHELL_TOOLS + ['cmake', 'g++']:
        if tool not in without:
            found = shutil.which(tool)
            assert found, f'{tool} not found on this machine'
            (bin_dir / tool).symlink_to(found)
    python = bin_dir / 'python3.11'
    if broken_python:  # an interpreter without the venv module (Debian without python3-venv)
        python.write_text('#!/bin/sh\nexit 1\n')
        python.chmod(0o755)
    else:
        python.symlink_to(getattr(sys, '_base_executable', sys.executable))
    return bin_dir


def _check_tools(bin_dir: Path):
    env = {'PATH': str(bin_dir), 'HOME': str(bin_dir)}
    return subprocess.run(['/bin/bash', str(SETUP), '--check-tools'], env=env,
                          capture_output=True, text=True, timeout=60)


def test_check_tools_passes_with_everything_present(tmp_path):
    result = _check_tools(_bin_dir(tmp_path))
    assert result.returncode == 0, result.stderr
    assert 'tools ok' in result.stdout


@pytest.mark.parametrize('missing', [('cmake',), ('g++',), ('cmake', 'g++')])
def test_check_tools_names_a_missing_compiler_or_cmake(tmp_path, missing):
    result = _check_tools(_bin_dir(tmp_path, without=missing))
    assert result.returncode == 1
    for tool in missing:
        assert 'missing tools: ' in result.stderr and tool in result.stderr
    assert 'apt-get install ' + ' '.join(sorted(missing)) in result.stderr, result.stderr


def test_check_tools_names_python3_venv(tmp_path):
    result = _check_tools(_bin_dir(tmp_path, broken_python=True))
    assert result.returncode == 1
    assert 'python3-venv' in result.stderr, result.stderr


def test_failed_pip_install_stops_setup_and_writes_no_stamp(tmp_path):
    requirements = tmp_path / 'requirements.txt'
    requirements.write_text('abs-no-such-package-anywhere==0.0.0\n')
    venv = tmp_path / 'venv'
    empty = tmp_path / 'no_wheels'
    empty.mkdir()
    env = dict(os.environ)
    env.update({
        'ABS_VENV': str(venv), 'ABS_REQUIREMENTS': str(requirements),
        'ABS_SETUP_LOG_DIR': str(tmp_path / 'logs'),
        'PIP_NO_INDEX': '1', 'PIP_CONFIG_FILE': os.devnull, 'PIP_FIND_LINKS': str(empty),
    })
    for attempt in (1, 2):  # the second run must redo the install, not trust a stamp
        result = subprocess.run(['bash', str(SETUP), '--deps-only'], env=env,
                                capture_output=True, text=True, timeout=240)
        assert result.returncode != 0, result.stdout
        assert 'pip install -r' in result.stdout, f'attempt {attempt}: {result.stdout}'
        assert 'ERROR: pip install' in result.stderr and 'failed' in result.stderr
        assert 'abs-no-such-package-anywhere' in result.stderr  # pip's own reason is shown
        assert not (venv / '.abs_requirements.sha256').exists()
        assert 'python environment ready' not in result.stdout
