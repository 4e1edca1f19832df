from setuptools import find_packages, setup

package_name = 'isac_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['scenarios/*.yaml', 'config/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='isac-ros2 developers',
    maintainer_email='dev@isac-ros2.example.org',
    description='Shared mission contract: scenario, vehicle parameters, sim time, topic names and QoS, units, node runtime.',
    license='Apache-2.0',
)
