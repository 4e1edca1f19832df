from glob import glob

from setuptools import find_packages, setup

package_name = 'isac_beamformer'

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
    description='Channel model, per-slot SCA+SDR ISAC beamforming (paper P2.5, Prop. 1), the beamformer service node and the sensing monitor.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'beamformer = isac_beamformer.beamformer_node:main',
            'sensing_monitor = isac_beamformer.sensing_monitor_node:main',
        ],
    },
)
