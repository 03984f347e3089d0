"""ament_python packaging of abs_estimator (the standard ROS 2 template); built by colcon from
ros2_ws/.

Console scripts land in install/abs_estimator/lib/abs_estimator/; config/*.yaml goes to
share/abs_estimator/config/.
"""
from glob import glob

from setuptools import setup

package_name = 'abs_estimator'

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
    description='Road-parameter (theta) observer node: estimates the LuGre road parameter from '
                'the wheel speed and the brake input.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'estimator_node = abs_estimator.estimator_node:main',
        ],
    },
)
