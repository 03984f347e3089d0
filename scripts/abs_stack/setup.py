"""ament_python packaging of abs_stack, the stack's orchestration (run, record, replay, summarise).

Built by colcon from ros2_ws/ (ros2_ws/src/abs_stack links here). Console scripts land in
install/abs_stack/lib/abs_stack/; config/*.yaml and the Foxglove layout go to
share/abs_stack/config/.
"""
from glob import glob

from setuptools import find_packages, setup

package_name = 'abs_stack'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=[package_name, package_name + '.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.json')),
    ],
    install_requires=['setuptools'],
    tests_require=['pytest'],  # colcon test runs pytest (in test/) only when this names it
    zip_safe=False,
    maintainer='ABS stack maintainers',
    maintainer_email='maintainers@users.noreply.github.com',
    description='Orchestration of the ABS graph: run_stack, the MCAP recorder, replay and '
                're-simulation, run summaries, figures and the one-process loop.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'run_stack = abs_stack.run_stack:main',
            'recorder = abs_stack.recorder:main',
            'replay = abs_stack.replay.cli:main',
            'summary = abs_stack.summary:main',
            'run_figures = abs_stack.run_figures:main',
            'ring = abs_stack.ring:main',
            'plot_theta = abs_stack.theta_figure:main',
        ],
    },
)
