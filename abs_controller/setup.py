"""ament_python packaging of abs_controller (the standard ROS 2 template); built by colcon from
ros2_ws/.

Console scripts land in install/abs_controller/lib/abs_controller/; config/*.yaml goes to
share/abs_controller/config/.
"""
from glob import glob

from setuptools import setup

package_name = 'abs_controller'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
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
    description='Direct adaptive fuzzy (DAFC) slip controller node, plain and lifecycle variants.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller_node = abs_controller.controller_node:main',
            'lifecycle_controller_node = abs_controller.lifecycle_controller_node:main',
        ],
    },
)
