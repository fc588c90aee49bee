from setuptools import find_packages, setup

package_name = 'hammer_sensors'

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
    maintainer='Forging cell maintainers',
    maintainer_email='maintainers@forging-cell.invalid',
    description='Sensor driver, operating-handle teleop, and bag record/play/info for the forging cell.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sensor_driver = hammer_sensors.driver_node:main',
            'handle_teleop = hammer_sensors.teleop_node:main',
            'record = hammer_sensors.bag.record:main',
            'play = hammer_sensors.bag.play:main',
            'info = hammer_sensors.bag.info:main',
            'reindex = hammer_sensors.bag.reindex:main'
        ],
    },
)
