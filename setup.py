from glob import glob

from setuptools import find_packages, setup

package_name = 'kaplan_fcr_ros'


def files(pattern):
    return [p for p in glob(pattern, recursive=True) if not p.endswith('/')]


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', files('launch/*.py') + files('launch/*.xml')),
        ('share/' + package_name + '/config/units', files('config/units/*.yaml')),
        ('share/' + package_name + '/config/characteristics', files('config/characteristics/*')),
        ('share/' + package_name + '/config/requirements', files('config/requirements/*.yaml')),
        ('share/' + package_name + '/config/programmes', files('config/programmes/*.yaml')),
        ('share/' + package_name + '/config/ros', files('config/ros/*.yaml')),
        ('share/' + package_name + '/config/plc', files('config/plc/*.yaml')),
        ('share/' + package_name + '/bags', files('bags/**/*')),
    ],
    install_requires=['setuptools', 'pymodbus==3.16.3'],
    zip_safe=False,
    maintainer='kaplan_fcr_ros developers',
    maintainer_email='kaplan-fcr-ros@example.invalid',
    description='Nordic FCR prequalification test bench: ROS 2 nodes around a simulated '
                'Kaplan unit',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'kaplan-fcr = kaplan_fcr_ros.cli:main',
            'fcr_injector = kaplan_fcr_ros.ros.injector:main',
            'fcr_governor = kaplan_fcr_ros.ros.governor:main',
            'kaplan_plant = kaplan_fcr_ros.ros.plant:main',
            'fcr_evaluator = kaplan_fcr_ros.ros.evaluator:main',
            'mcap_recorder = kaplan_fcr_ros.ros.recorder:main',
        ],
    },
)
