from glob import glob

from setuptools import find_packages, setup

package_name = 'uav_dynamics_sim'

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
    description='3-DoF and 6-DoF quadrotor models (paper eqs. 13, 21/36), cascaded PID tracker and the simulated plant node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant = uav_dynamics_sim.plant_node:main',
        ],
        # the vehicle models (uav_dynamics_sim.vehicle_models); another distribution adds its own the same way
        'isac.vehicle_models': [
            '3dof = uav_dynamics_sim.vehicle_models.three_dof:SPEC',
            '6dof = uav_dynamics_sim.vehicle_models.six_dof:SPEC',
        ],
    },
)
