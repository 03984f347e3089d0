#!/usr/bin/env python3
"""Point the PyPI ROS wheels' CMake exports at *this* interpreter's headers. Idempotent.

The ros-jazzy-* wheels were built under /opt/python/cpXY-cpXY/ and about a dozen of their
``share/*/cmake/*__rosidl_generator_pyExport*.cmake`` files hard-code that build interpreter's
include directories (Python.h and numpy's headers) in INTERFACE_INCLUDE_DIRECTORIES.  CMake's
generate step rejects non-existent include paths, so building any rosidl interface package
(abs_msgs) fails until they are rewritten to ``sysconfig``'s include dir and
``numpy.get_include()``.

Run with the venv's python after every wheel install (scripts/setup.sh does, on every run):
files already fixed contain no /opt/python path and are left untouched.

Usage: fix_wheel_cmake.py [PREFIX]    (PREFIX defaults to sys.prefix, i.e. the venv root)
Exit status 0 when every hard-coded path was mapped, 1 if one could not be (listed on stderr).
"""

import os
import re
import sys
import sysconfig
from pathlib import Path

# A hard-coded build-interpreter path, up to the next CMake list separator or quote.
_BUILD_PATH = re.compile(r'/opt/python/cp\d+-cp\d+[^";\s)]*')


def _replacement(path: str, python_include: str, numpy_include: str):
    """The local equivalent of one /opt/python/... path, or None if it is not known."""
    if re.search(r'/site-packages/numpy/(_core|core)/include$', path):
        return numpy_include
    if re.search(r'/include/python\d+\.\d+[a-z]*$', path):
        return python_include
    return None


def fix(prefix: Path) -> int:
    import numpy  # imported here so that --help works without numpy

    python_include = sysconfig.get_paths()['include']
    numpy_include = numpy.get_include()
    for needed in (python_include, numpy_include):
        if not os.path.isdir(needed):
            print(f'fix_wheel_cmake: include dir {needed} does not exist', file=sys.stderr)
            return 1

    changed, unknown = [], []
    share = prefix / 'share'
    for cmake_file in sorted(share.glob('*/cmake/*.cmake')):
        text = cmake_file.read_text()
        if '/opt/python/' not in text:
            continue

        def substitute(match):
            new = _replacement(match.group(0), python_include, numpy_include)
            if new is None:
                unknown.append(f'{cmake_file}: {match.group(0)}')
                return match.group(0)
            return new

        new_text = _BUILD_PATH.sub(substitute, text)
        if new_text != text:
            tmp = cmake_file.with_name(cmake_file.name + '.tmp')
            tmp.write_text(new_text)
            os.replace(tmp, cmake_file)  # atomic: a crash never leaves a half-written file
            changed.append(cmake_file)

    for path in changed:
        print(f'fix_wheel_cmake: fixed {path.relative_to(prefix)}')
    if unknown:
        print('fix_wheel_cmake: cannot map these build paths:\n  ' + '\n  '.join(unknown),
              file=sys.stderr)
        return 1
    return 0


def main(argv):
    if len(argv) > 1 and argv[1] in ('-h', '--help'):
        print(__doc__)
        return 0
    prefix = Path(argv[1] if len(argv) > 1 else sys.prefix).resolve()
    if not (prefix / 'share').is_dir():
        print(f'fix_wheel_cmake: {prefix}/share does not exist (not a ROS wheel prefix)',
              file=sys.stderr)
        return 1
    return fix(prefix)


if __name__ == '__main__':
    sys.exit(main(sys.argv))
