from glob import glob

from setuptools import find_packages, setup

package_name = 'hammer_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    # The operator page's files (HTML, JS, CSS, the vendored plot library and its licence).
    package_data={package_name: ['hmi/static/*.*', 'hmi/static/vendor/*/*',
                                 # the records database's migrations (alembic reads them from files)
                                 'records/migrations/*.py', 'records/migrations/*.mako',
                                 'records/migrations/versions/*.py']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Forging cell maintainers',
    maintainer_email='maintainers@forging-cell.invalid',
    description='TC, PID and fuzzy-PID ram position control, blow-energy planner, and the cell bring-up.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller = hammer_control.controller.controller_node:main',
            'planner = hammer_control.planner.planner_node:main',
            'cell = hammer_control.lab.cell_command:main',
            'cellctl = hammer_control.hmi.cellctl:main',
            'control_stack = hammer_control.controller.control_stack:main',
            'hmi = hammer_control.hmi.node:main',
            'records = hammer_control.records.records_node:main',
            'hmi_accounts = hammer_control.hmi.accounts_cli:main'
        ],
    },
)
