"""ament_python packaging for pathcoord_ros.

Installs the ament way, so that ``ros2 run pathcoord_ros path_coordinator`` works on a
Jazzy system: the resource marker goes to ``share/ament_index/resource_index/packages``,
``package.xml``, ``config/`` (parameters, demo scene, RViz view), ``launch/`` and the demo
assets to ``share/pathcoord_ros/``, and the executables (see setup.cfg) to ``lib/pathcoord_ros/``.
"""

from glob import glob

from setuptools import find_packages, setup

package_name = "pathcoord_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench", "bench.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml") + glob("config/*.rviz"))),
        ("share/" + package_name + "/config/meshes", sorted(glob("config/meshes/*"))),
        ("share/" + package_name + "/launch", sorted(glob("launch/*.launch.py"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pathcoord_ros developers",
    maintainer_email="pathcoord@example.com",
    description="Shortest collision-free 3D tours among polyhedral obstacles (MGA + RCA, Hopfield TSP).",
    license="Apache-2.0",
    python_requires=">=3.11",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "path_coordinator = pathcoord_ros.ros.entry:path_coordinator",
            "path_coordinator_lifecycle = pathcoord_ros.ros.entry:path_coordinator_lifecycle",
            "pathcoord_demo = pathcoord_ros.ros.demo_client:main",
            "pathcoord = pathcoord_ros.cli:main",
        ],
    },
)
