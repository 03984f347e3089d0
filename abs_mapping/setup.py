"""ament_python packaging of abs_mapping; built by colcon from ros2_ws/ (see README.md).

Console scripts land in install/abs_mapping/lib/abs_mapping/ and are resolved at run time, so the build
succeeds before the modules exist.  Data folders are optional (a glob may match nothing):
config/*.yaml, scenarios/*.yaml and data/* next to this file or inside the Python package are
copied to share/abs_mapping/<folder>/; the ones inside the Python package are also installed as
package data, for importlib.resources.
"""
from glob import glob
import os

from setuptools import setup

package_name = 'abs_mapping'
here = os.path.dirname(os.path.abspath(__file__))
DATA_FOLDERS = ('config', 'scenarios', 'data')
PATTERNS = {'config': '*.yaml', 'scenarios': '*.yaml', 'data': '*'}


def _files(pattern):
    """Files (not folders) matching pattern relative to this directory, sorted."""
    return sorted(p for p in glob(pattern, root_dir=here) if os.path.isfile(os.path.join(here, p)))


data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
]
package_data = []
for folder in DATA_FOLDERS:
    pattern = PATTERNS[folder]
    files = _files(os.path.join(folder, pattern)) + _files(os.path.join(package_name, folder, pattern))
    if files:
        data_files.append(('share/' + package_name + '/' + folder, files))
    package_data.append(folder + '/' + pattern)

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    package_data={package_name: package_data},
    data_files=data_files,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='ABS stack maintainers',
    maintainer_email='maintainers@users.noreply.github.com',
    description='Mapping-net node: feedforward net approximating the optimal slip surface lambda_d = M(theta, omega), plus its training script.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mapping_node = abs_mapping.mapping_node:main',
            'train_mapping = abs_mapping.train:main',
        ],
    },
)
