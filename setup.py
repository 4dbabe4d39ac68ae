"""ament_python package definition of silc_ros (also installs with plain pip)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "silc_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["silc_ros", "silc_ros.*", "msg_tools", "msg_tools.*"]),
    package_data={"msg_tools": ["data/*.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*")),
    ],
    python_requires=">=3.10",
    install_requires=["numpy", "scipy", "numba", "matplotlib", "PyYAML", "mcap", "zstandard", "foxglove-sdk"],
    zip_safe=False,
    maintainer="silc_ros developers",
    maintainer_email="silc-ros@example.org",
    description="Spatial iterative learning control (SILC, HO-SILC, SILC-MPC) e-jet printer cell for ROS 2",
    license="Apache-2.0",
    tests_require=["pytest"],
    # real AFM files in (msg_tools.afm) and scan processing (silc_ros.scan); `make setup` installs them
    extras_require={"afm": ["gwyfile", "igor2", "tifffile", "scikit-image"]},
    entry_points={
        "console_scripts": [
            "silc-sim = silc_ros.cli.sim:main",
            "silc-rmc = silc_ros.cli.rmc:main",
            "silc-cell = silc_ros.cli.cell:main",
            "silc-virtual-lab = silc_ros.cli.virtual_lab:main",
            "silc-ident = silc_ros.cli.ident:main",
            "printer_node = silc_ros.ros.printer_node:main",
            "controller_node = silc_ros.ros.controller_node:main",
            "supervisor_node = silc_ros.ros.supervisor_node:main",
            "msg-tools = msg_tools.cli:main",
        ],
    },
)
