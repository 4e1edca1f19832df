from glob import glob

from setuptools import find_packages, setup

package_name = 'isac_planner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['*.yaml', '*/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='isac-ros2 developers',
    maintainer_email='dev@isac-ros2.example.org',
    description='Control-parametrised trajectory optimisation (P1 3-DoF, P2 6-DoF) with the exact penalty method, Algorithm 1 and the P0 benchmark; the planner node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'planner = isac_planner.planner_node:main',
        ],
        # the schemes of Algorithm 1 (isac_planner.schemes); another distribution adds its own the same way
        'isac.schemes': [
            'P0 = isac_planner.schemes.p0:SPEC',
            'P1 = isac_planner.schemes.p1:SPEC',
            'P2 = isac_planner.schemes.p2:SPEC',
        ],
    },
)
