from setuptools import find_packages, setup

package_name = 'hammer_msgs_py'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    # The Fast DDS participant profile every process of the project starts with (runtime.py).
    package_data={package_name: ['fastdds_profile.xml', 'fastdds_profile_localhost.xml']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Forging cell maintainers',
    maintainer_email='maintainers@forging-cell.invalid',
    description='Interface contract of the forging cell: names, QoS, units, typed validating adapters.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [

        ],
    },
)
