from setuptools import find_packages, setup

package_name = 'hammer_plant'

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
    description='Hydraulic plant simulator of the free forging hammer (servo valve to ram and workpiece).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_sim = hammer_plant.plant_node:main',
            'manipulator_sim = hammer_plant.manipulator_node:main',
        ],
    },
)
