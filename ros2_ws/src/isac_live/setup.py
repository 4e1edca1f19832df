from setuptools import find_packages, setup

package_name = 'isac_live'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='isac-ros2 developers',
    maintainer_email='dev@isac-ros2.example.org',
    description='Live view: the running mission graph served to Foxglove over WebSocket (foxglove-sdk).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'live = isac_live.live_node:main',
        ],
    },
)
