from glob import glob

from setuptools import find_packages, setup

package_name = 'isac_bringup'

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
    description='Mission entry script and its config, the rosbag2 recorder and the scene visualizer.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = isac_bringup.recorder_node:main',
            'visualizer = isac_bringup.visualizer_node:main',
        ],
    },
)
