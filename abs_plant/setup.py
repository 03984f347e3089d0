"""ament_python packaging of abs_plant (the standard ROS 2 template); built by colcon from
ros2_ws/.

Console scripts land in install/abs_plant/lib/abs_plant/; config/*.yaml goes to
share/abs_plant/config/.
"""
from glob import glob

from setuptools import setup

package_name = 'abs_plant'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    package_data={'abs_plant': ['scenarios/*.yaml']},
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
    description='Quarter-vehicle plant with lumped LuGre tyre friction, as a lockstep ROS 2 node '
                'publishing /clock, wheel_state and ground truth.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_node = abs_plant.plant_node:main',
        ],
    },
)
