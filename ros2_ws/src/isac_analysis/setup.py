from setuptools import find_packages, setup

package_name = 'isac_analysis'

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
    description='Analysis of recorded missions: bag I/O and provenance, metrics, verdict, figures, animation, '
                'comparison, results table.',
    license='Apache-2.0',
)
