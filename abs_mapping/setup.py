"""ament_python packaging of abs_mapping (the standard ROS 2 template); built by colcon from
ros2_ws/.

Console scripts land in install/abs_mapping/lib/abs_mapping/; config/*.yaml goes to
share/abs_mapping/config/.
"""
from glob import glob

from setuptools import setup

package_name = 'abs_mapping'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    package_data={'abs_mapping': ['data/*.npz']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    tests_require=['pytest'],  # colcon test runs pytest (in test/) only when this names it
    zip_safe=False,
    maintainer='ABS stack maintainers',
    maintainer_email='maintainers@users.noreply.github.com',
    description='Mapping-net node: feedforward net approximating the optimal slip surface '
                'lambda_d = M(theta, omega), plus its training script.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mapping_node = abs_mapping.mapping_node:main',
            'train_mapping = abs_mapping.train:main',
        ],
    },
)
